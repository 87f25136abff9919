"""The sample schema's old import path: it lives on the ground floor, selfd/core/schema.py, so
that the world, the models and the data share it without importing each other."""
from selfd.core.schema import (AGENT_FIELDS, COMMANDS, DT, EGO_LENGTH, EGO_WIDTH, FORWARD, K, LEFT,  # noqa: F401
                               META_COLUMNS, RIGHT, TIMES_OF_DAY, WEATHERS, Sample, command_from_waypoints,
                               to_ego_frame)
