"""One outcome vocabulary for single runs, batches, studies and sweeps.

Every simulation ends in exactly one :class:`Status`. A run that did not complete carries
a :class:`Stop`: when it ended, what ran away (or what the integrator said), and one line
for people. Partial data are always kept; nothing here raises.

=============  =====  ==========================================================
status         exit   meaning
=============  =====  ==========================================================
completed      0      the horizon was reached and nothing ran away
failed         1      the integrator gave up for a reason of its own
singular       3      a real zero crossing of the controller's denominator
                      (LABC: D = xi1'') where the numerator (N) does not vanish
diverged       4      a value became non-finite, or a state, error or input
                      passed its documented bound (which one, and when, is said)
left_region    5      the plant left the region where its map to the chained form
                      holds (a machine's passive angle reached its limit): when and
                      where is said
interrupted    130    stopped by the user (Ctrl-C); the data up to then are kept
=============  =====  ==========================================================

Exit code 2 is bad input (a one-line message naming the key and the fix); it never
comes with a result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any


class Status(str, Enum):
    """How a run ended. Compares equal to its string value (``Status.SINGULAR == "singular"``)."""

    COMPLETED = "completed"
    FAILED = "failed"
    SINGULAR = "singular"
    DIVERGED = "diverged"
    LEFT_REGION = "left_region"
    INTERRUPTED = "interrupted"

    def __str__(self) -> str:
        return self.value


#: Exit code of the command line for each status.
EXIT_CODES: dict[Status, int] = {
    Status.COMPLETED: 0,
    Status.FAILED: 1,
    Status.SINGULAR: 3,
    Status.DIVERGED: 4,
    Status.LEFT_REGION: 5,
    Status.INTERRUPTED: 130,
}
#: Exit code for bad input (file, key, value or option).
EXIT_BAD_INPUT = 2
#: Default bound on the magnitude of states and inputs: a run past it has diverged.
DIVERGENCE_BOUND = 1e8


@dataclass(frozen=True)
class Stop:
    """Why and when a run that did not complete ended.

    Attributes
    ----------
    status : Status
        Never ``COMPLETED``.
    time : float
        When it happened, seconds: for ``singular``, the located zero crossing of the
        denominator; for ``diverged``, the first time the quantity passed its bound; for
        ``left_region``, the located time the plant reached the border of its map's region.
    message : str
        One line for people: what happened, where, and what to try.
    quantity : str or None
        The signal that ran away (``"e2"``, ``"u2"``, ``"xi2_ez"``, ...) or crossed zero
        (``"D"``).
    value : float or None
        Its value when the run stopped.
    detected_at : float or None
        When the simulator noticed (a continuous run stops a little before a pole).
    state : list of float
        The state at ``detected_at`` (plant coordinates), when known.
    details : dict
        Anything else worth keeping (LABC: ``D``, ``N``, the crossing verdict).
    """

    status: Status
    time: float
    message: str
    quantity: str | None = None
    value: float | None = None
    detected_at: float | None = None
    state: list[float] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status == Status.COMPLETED:
            raise ValueError("a Stop describes a run that did not complete; status 'completed' has none")
        object.__setattr__(self, "status", Status(self.status))

    # Attribute access to the LABC diagnosis kept for readability at call sites.
    @property
    def D(self) -> float | None:
        """The denominator when the run stopped (LABC's D), if recorded."""
        return self.details.get("D")

    @property
    def N(self) -> float | None:
        """The numerator when the run stopped (LABC's N), if recorded."""
        return self.details.get("N")

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {"status": self.status.value, "time": self.time, "message": self.message,
                "quantity": self.quantity, "value": self.value, "detected_at": self.detected_at,
                "state": list(self.state), **{k: v for k, v in self.details.items()}}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Stop":
        """Inverse of :meth:`to_dict`."""
        known = {"status", "time", "message", "quantity", "value", "detected_at", "state"}
        return cls(status=Status(data["status"]), time=data["time"], message=data["message"],
                   quantity=data.get("quantity"), value=data.get("value"), detected_at=data.get("detected_at"),
                   state=list(data.get("state") or []),
                   details={k: v for k, v in data.items() if k not in known})
