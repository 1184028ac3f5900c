"""The reconfiguration Catoms of one process: what a wave of a round does to them, and what they say at the end.

The round loop (``runners.reconfiguration``) and a Catom process (:mod:`.host`) both drive their
Catoms through a :class:`Crew`, so a run is the same whether all Catoms are in one process or
spread over several: a wave hands each Catom what reached it, in id order, and lets it act or not.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from ...planner.traffic_light import deadlock_in
from .catom import ReconfigurationCatom


class Crew:
    """``catoms`` (in id order) and their tallies."""

    def __init__(self, catoms: Sequence[ReconfigurationCatom]) -> None:
        self.catoms = sorted(catoms, key=lambda c: c.node_id)
        self.leaders = [c.leader for c in self.catoms if c.leader is not None]

    def wave(self, busy: bool, act: bool) -> None:
        """Let every Catom that got messages (or, with ``busy``, has something under way) handle them; act if ``act``."""
        for catom in self.catoms:
            if catom.inbox or (busy and catom.busy):
                catom.on_round(act)

    @property
    def arrivals(self) -> int:
        """Legs ended so far (a run whose Catoms move without any arriving is going in circles)."""
        return sum(c.arrivals for c in self.catoms)

    @property
    def finished(self) -> int:
        """Units of this crew's leaders that are where the plan sends them."""
        return sum(leader.finished for leader in self.leaders)

    def tallies(self) -> dict[str, Any]:
        """The policy's counts, summed over the crew (JSON-ready; MMs as ``"x,y,z"``)."""
        reasons: Counter[str] = Counter()
        mms: Counter[str] = Counter()
        for c in self.catoms:
            reasons.update(c.fallback_reasons)
            mms.update({",".join(map(str, mm)): n for mm, n in c.fallback_mms.items()})
        return {
            "policy_legs": sum(c.policy_legs for c in self.catoms),
            "fallbacks": sum(c.fallbacks for c in self.catoms),
            "fallback_reasons": dict(reasons),
            "fallback_mms": dict(mms),
            "decisions": sum(c.decisions for c in self.catoms),
            "forced": sum(c.forced for c in self.catoms),
        }

    def waiting(self) -> dict[str, Any]:
        """Who waits for whom, in words: the cause first (units under way, stuck Catoms), then units waiting for a light."""
        waiting = [w for leader in self.leaders for w in leader.waiting()]
        stuck = [
            f"catom {c.node_id} (unit {c.unit}) at {c.cell} cannot reach {c.leg.goal}"
            for c in self.catoms
            if c.leg is not None
        ]
        keeper = next((c.keeper for c in self.catoms if c.keeper is not None), None)
        deadlock = deadlock_in(keeper.wait_links()) if keeper is not None else None
        return {
            "under_way": [w for w in waiting if "waits for the light" not in w],
            "stuck": stuck,
            "for_light": [w for w in waiting if "waits for the light" in w],
            "deadlock": None if deadlock is None else str(deadlock),
        }
