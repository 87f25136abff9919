"""Monocular visual odometry for web driving video (Table 2's VO rows)."""
from selfd.vo.frames import FrameEstimates, estimate_frames, rows_by_video, track_labels, video_root
from selfd.vo.odometry import VideoOdometry, VOConfig, video_odometry

__all__ = ["FrameEstimates", "VOConfig", "VideoOdometry", "estimate_frames", "rows_by_video",
           "track_labels", "video_odometry", "video_root"]
