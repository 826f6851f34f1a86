"""Which (v, w) the gateway sends to the robot: the newest fresh control_cmds, or (0, 0).

A command is fresh while its age, measured from its *receipt* on the pipeline clock, is within
gateway.command_deadline.  Messages with header.valid False never reach the robot (NaN/inf never get this far:
the message decoder rejects them, and so does the protocol encoder).  The gate logs once when it starts sending
(0, 0) for lack of fresh commands and once when commands resume.
"""
from __future__ import annotations

import logging
import math

from common import messages as m


class CommandGate:
    def __init__(self, deadline: float, log: logging.Logger | None = None,
                 v_limit: float = math.inf, w_limit: float = math.inf):
        if deadline <= 0:
            raise ValueError("command deadline must be > 0")
        self.deadline = deadline
        # A command beyond what the robot can physically do is a controller fault, not something to clip.
        self.v_limit, self.w_limit = v_limit, w_limit
        self.log = log or logging.getLogger("loomo_gateway")
        self._v = self._w = 0.0
        self._received: float | None = None
        self._stopped = None         # None: nothing sent yet; True: sending (0, 0) for staleness
        self.accepted = 0
        self.rejected = 0

    def accept(self, msg: m.ControlCmds, received: float) -> bool:
        """Take a control_cmds message received at pipeline time `received`; False if it was refused."""
        if (not msg.header.valid or not (math.isfinite(msg.v) and math.isfinite(msg.w))
                or abs(msg.v) > self.v_limit or abs(msg.w) > self.w_limit):
            self.rejected += 1
            if self.rejected <= 5 or self.rejected % 100 == 0:
                self.log.warning("control_cmds #%d refused (valid=%s, v=%r, w=%r): not sent to the robot",
                                 self.rejected, msg.header.valid, msg.v, msg.w)
            return False
        self._v, self._w, self._received = float(msg.v), float(msg.w), received
        self.accepted += 1
        return True

    def fresh(self, now: float) -> bool:
        return self._received is not None and now - self._received <= self.deadline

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
