"""Import robosuite without its start-up chatter.

robosuite warns on every import that no private macro file exists and that optional robot
packages are missing, and logs each controller file it loads. We provide the private macros
module it looks for (console level ERROR) instead of writing into site-packages.
"""
from __future__ import annotations

import logging
import sys
import types

if "robosuite.macros_private" not in sys.modules:
    private = types.ModuleType("robosuite.macros_private")
    private.CONSOLE_LOGGING_LEVEL = "ERROR"
    private.FILE_LOGGING_LEVEL = None
    sys.modules["robosuite.macros_private"] = private
logging.getLogger("OpenGL").setLevel(logging.WARNING)

import robosuite  # noqa: E402,F401

logging.getLogger("robosuite_logs").setLevel(logging.ERROR)
logging.getLogger("robosuite_logs").propagate = False
