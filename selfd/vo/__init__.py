"""Monocular visual odometry for web driving video (Table 2's VO rows): config.py (VOConfig),
odometry.py (one video), frames.py (a store's frames), measure.py (its errors on the web preset).
The package imports none of them: a labeler's config needs VOConfig without OpenCV."""
