"""Which (v, w) the gateway sends to the robot: the newest fresh control_cmds, or (0, 0).

A command is fresh while its age, measured from its *receipt* on the pipeline clock, is within
gateway.command_deadline.  Refused, never reaching the robot, and counted by reason (`refused`):
- "invalid": header.valid False (NaN/inf never get this far: the message decoder rejects them, and so does the
  protocol encoder);
- "limits": |v| or |w| beyond the configured robot.v_max / robot.w_max (a command the controller may not give is a
  fault or someone else's, not something to clip: 1.9 m/s from a stray client was executed when only the
  physical 2 m/s was checked);
- "source": header.source or header.frame not the topic table's for control_cmds (its publisher, "control", and
  "world"): a well-formed x_imu payload published on control_cmds decodes as a command, and was executed as one;
- "stale": a stamp more than the deadline older (or newer) than its receipt: a command computed that long ago
  no longer fits the robot's state.
After the robot reconnects (`hold_until_state`), nothing is forwarded until its first state frame, and then only
commands stamped after it: a robot back within 0.3 s first received 5 commands computed for its state before.
This guards against mistakes, not against an attacker, who can set any header: that is the router's access
control.  The gate logs once when it starts sending (0, 0) for lack of fresh commands and once when commands resume.
"""
from __future__ import annotations

import logging
import math

from common import messages as m


LIMIT_TOLERANCE = 1e-6       # [m/s, rad/s] float32 round trips of a command exactly at the limit


class CommandGate:
    def __init__(self, deadline: float, log: logging.Logger | None = None,
                 v_limit: float = math.inf, w_limit: float = math.inf, source: str | None = None,
                 frame: str | None = None):
        """v_limit, w_limit: the largest |v|, |w| passed; source, frame: the only header.source and header.frame
        passed (None: any)."""
        if deadline <= 0:
            raise ValueError("command deadline must be > 0")
        self.deadline = deadline
        self.v_limit, self.w_limit = v_limit, w_limit
        self.source, self.frame = source, frame
        self.log = log or logging.getLogger("loomo_gateway")
        self._v = self._w = 0.0
        self._received: float | None = None
        self._stamp = -math.inf      # header.stamp of the held command
        self._hold_before = -math.inf  # commands stamped before this are not forwarded (robot reconnected)
        self._stopped = None         # None: nothing sent yet; True: sending (0, 0) for staleness
        self.accepted = 0
        self.rejected = 0
        self.refused: dict[str, int] = {}

    def _refusal(self, msg: m.ControlCmds, received: float) -> str | None:
        h = msg.header
        if not h.valid or not (math.isfinite(msg.v) and math.isfinite(msg.w)):
            return "invalid"
        if (self.source is not None and h.source != self.source) or (self.frame is not None and h.frame != self.frame):
            return "source"
        if abs(msg.v) > self.v_limit + LIMIT_TOLERANCE or abs(msg.w) > self.w_limit + LIMIT_TOLERANCE:
            return "limits"
        if abs(received - h.stamp) > self.deadline:
            return "stale"
        return None

    def accept(self, msg: m.ControlCmds, received: float) -> bool:
        """Take a control_cmds message received at pipeline time `received`; False if it was refused."""
        reason = self._refusal(msg, received)
        if reason is not None:
            self.rejected += 1
            self.refused[reason] = self.refused.get(reason, 0) + 1
            if self.rejected <= 5 or self.rejected % 100 == 0:
                self.log.warning("control_cmds #%d refused (%s: valid=%s, source=%r, frame=%r, stamp %.3f received "
                                 "%.3f, v=%r, w=%r; limits %.2f m/s, %.2f rad/s): not sent to the robot",
                                 self.rejected, reason, msg.header.valid, msg.header.source, msg.header.frame,
                                 msg.header.stamp, received, msg.v, msg.w, self.v_limit, self.w_limit)
            return False
        self._v, self._w, self._received = float(msg.v), float(msg.w), received
        self._stamp = float(msg.header.stamp)
        self.accepted += 1
        return True

    def hold_until_state(self) -> None:
        """The robot (re)connected: forward nothing until `state_received`, then only commands stamped after."""
        self._hold_before = math.inf

    def state_received(self, now: float) -> None:
        """A robot state frame arrived at pipeline time `now` (called for every one; cheap)."""
        if self._hold_before == math.inf:
            self._hold_before = now

    @property
    def stamp(self) -> float | None:
        """header.stamp of the newest accepted command (None: none yet)."""
        return None if self._received is None else self._stamp

    def fresh(self, now: float) -> bool:
        return (self._received is not None and now - self._received <= self.deadline
                and self._stamp >= self._hold_before)

    def command(self, now: float) -> tuple[float, float]:
        """The (v, w) to send at pipeline time `now`."""
        if self.fresh(now):
            if self._stopped:
                self.log.info("control_cmds resumed: forwarding (v=%.3f, w=%.3f)", self._v, self._w)
            self._stopped = False
            return self._v, self._w
        if not self._stopped:
            if self._received is None:
                self.log.info("no control_cmds received yet: sending (0, 0)")
            else:
                self.log.warning("no fresh control_cmds for %.2f s (deadline %.2f s): sending (0, 0)",
                                 now - self._received, self.deadline)
            self._stopped = True
        return 0.0, 0.0
