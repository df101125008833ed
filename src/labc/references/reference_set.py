"""The references of a task, by chained output, evaluated together.

Controllers declare which references they need and to which derivative order
(``Controller.reference_orders``); the engines evaluate them once per time and pass the
arrays on. xi2_ref may be left out when xi1_ref and xi3_ref are given: it is then the
flat-output map xi3_ref'' / xi1_ref'' (for display and for the error e2).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .base import Constant, Reference

#: Output names the references are given for.
REFERENCE_NAMES: tuple[str, ...] = ("xi1", "xi2", "xi3")


@dataclass(frozen=True)
class References:
    """xi1_ref, xi2_ref (optional) and xi3_ref.

    Attributes
    ----------
    xi1, xi3 : Reference
        References of the flat outputs.
    xi2 : Reference or None
        Reference of xi2; None means xi3_ref'' / xi1_ref'' (defined where xi1_ref'' != 0).
    admissible : bool
        True when xi3_ref'' = xi2_ref xi1_ref'' holds by construction (a planned or
        admissible-built reference): the three references are a trajectory of the plant.
    starts_on_state : bool
        True when the references were planned from the initial state itself, so every
        tracking error starts at exactly zero (a ``[plan]``).
    """

    xi1: Reference
    xi3: Reference
    xi2: Reference | None = None
    admissible: bool = False
    starts_on_state: bool = False

    @classmethod
    def zero(cls) -> "References":
        """All three references identically zero (positioning to the origin)."""
        zero = Constant(0.0)
        return cls(xi1=zero, xi3=zero, xi2=zero, admissible=True)

    def member(self, index: int) -> "References":
        """The references of one member of a batch (themselves when they are not batched)."""
        def pick(ref: Reference | None) -> Reference | None:
            return ref.member(index) if hasattr(ref, "member") else ref

        return References(xi1=pick(self.xi1), xi3=pick(self.xi3), xi2=pick(self.xi2), admissible=self.admissible,
                          starts_on_state=self.starts_on_state)

    def select(self, indices: np.ndarray) -> "References":
        """The references of the batch members ``indices``, in that order (a batch of ``len(indices)``)."""
        def pick(ref: Reference | None) -> Reference | None:
            return ref.select(indices) if getattr(ref, "batch_shape", ()) != () else ref

        return References(xi1=pick(self.xi1), xi3=pick(self.xi3), xi2=pick(self.xi2), admissible=self.admissible,
                          starts_on_state=self.starts_on_state)

    def __iter__(self):
        """``xi1, xi2, xi3 = references`` (xi2 may be None)."""
        return iter((self.xi1, self.xi2, self.xi3))

    def get(self, name: str) -> Reference | None:
        """The reference of output ``name`` (``"xi1"``, ``"xi2"``, ``"xi3"``)."""
        if name not in REFERENCE_NAMES:
            raise KeyError(f"no reference named {name!r}; references are {', '.join(REFERENCE_NAMES)}")
        return getattr(self, name)

    def evaluate(self, t: float | np.ndarray, orders: Mapping[str, int]) -> dict[str, np.ndarray | None]:
        """Derivatives ``0..orders[name]`` of each reference asked for (None where not given).

        Returns
        -------
        dict of str to ndarray
            Row ``k`` of ``out[name]`` is the k-th derivative; shape
            ``(order + 1,) + batch + shape(t)``.
        """
        out: dict[str, np.ndarray | None] = {}
        for name, order in orders.items():
            ref = self.get(name)
            out[name] = None if ref is None else ref.derivatives(t, order)
        return out

    def evaluate_members(self, t: np.ndarray, orders: Mapping[str, int],
                         members: np.ndarray) -> dict[str, np.ndarray | None]:
        """Like :meth:`evaluate`, row r for member ``members[r]`` of a batch at its own time ``t[r]``.

        Returns
        -------
        dict of str to ndarray
            Shape ``(order + 1, R)`` each: the same floats as ``self.member(members[r])``
            evaluated at ``t[r]``.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        members = np.asarray(members, dtype=int).reshape(-1)
        out: dict[str, np.ndarray | None] = {}
        for name, order in orders.items():
            ref = self.get(name)
            if ref is None:
                out[name] = None
            elif getattr(ref, "batch_shape", ()) == ():  # shared by every member
                out[name] = ref.derivatives(t, order)
            elif hasattr(ref, "derivative_along"):
                out[name] = np.stack([ref.derivative_along(t[:, None], k, members)[:, 0] for k in range(order + 1)])
            else:
                out[name] = np.stack([ref.member(int(i)).derivatives(ti, order) for i, ti in zip(members, t)], axis=-1)
        return out

    def values(self, t: float | np.ndarray) -> dict[str, np.ndarray]:
        """xi1_ref, xi2_ref, xi3_ref at ``t``; a missing xi2_ref is xi3_ref''/xi1_ref'' (NaN where undefined)."""
        from labc.plants.chained_form import ChainedForm

        r1 = self.xi1.derivatives(t, 2)
        r3 = self.xi3.derivatives(t, 2)
        if self.xi2 is not None:
            r2 = self.xi2.derivatives(t, 0)[0]
        else:
            r2 = ChainedForm.xi2_from_flat(r1[2], r3[2])
        shape = np.broadcast_shapes(r1[0].shape, r3[0].shape, np.shape(r2))
        return {"xi1": np.broadcast_to(r1[0], shape), "xi2": np.broadcast_to(r2, shape),
                "xi3": np.broadcast_to(r3[0], shape)}
