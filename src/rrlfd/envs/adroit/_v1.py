"""Gymnasium-Robotics' ``AdroitHand*-v1`` env classes, imported without its start-up notice.

Importing ``gymnasium_robotics`` 1.4.2 prints a notice on stderr that the v1 *dense* rewards of Door, Hammer
and Relocate changed (the sign bug of Gymnasium-Robotics PR #220). rrlfd computes its own rewards, so the
notice would only mislead; anything else printed during the import is passed on.
"""

from __future__ import annotations

import contextlib
import io
import sys

_NOTICE_MARKER = "Gymnasium-Robotics/pull/220"

_captured = io.StringIO()
with contextlib.redirect_stderr(_captured):
    from gymnasium_robotics.envs.adroit_hand.adroit_door import AdroitHandDoorEnv
    from gymnasium_robotics.envs.adroit_hand.adroit_hammer import AdroitHandHammerEnv
    from gymnasium_robotics.envs.adroit_hand.adroit_pen import AdroitHandPenEnv
    from gymnasium_robotics.envs.adroit_hand.adroit_relocate import AdroitHandRelocateEnv
for _line in _captured.getvalue().splitlines(keepends=True):
    if _NOTICE_MARKER not in _line:
        sys.stderr.write(_line)

__all__ = ["AdroitHandDoorEnv", "AdroitHandHammerEnv", "AdroitHandPenEnv", "AdroitHandRelocateEnv"]
