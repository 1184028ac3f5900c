"""Firmware of a meta-module reconfiguration: the roles that carry out a max-flow plan Catom by Catom.

Every Catom knows the plan before the run (the centralised half of the hybrid scheme: the flow is
computed from the initial and target shapes, which every Catom is given) and which unit it belongs
to (:mod:`.plan_setup`). The distributed half runs in three roles, one :class:`ReconfigurationCatom`
per Catom (:mod:`.catom`, its event handlers):

* the **light keeper** (:mod:`.keeper`: one Catom that never moves) serves the MM traffic light of
  every MM (docs/planners.md §5, centralised): ``LightRequest`` in, ``LightGrant`` out,
  ``LightRelease`` when a unit has entirely left an MM. It admits a unit into an MM only once the
  plan's dependencies for entering it are met (units cross each MM in planning order, which
  excludes deadlocks), and lets a source empty only if the rest of the structure stays connected.
  When a unit reports a hop closed by faults (``LinkClosed``) it plans the flow again without that
  MM link (:class:`~.keeper.Replan`) and says whether the target is still within reach;
* the **unit leader** (:mod:`.leader`: one Catom of each unit) walks its unit along its MM
  sequence, hop by hop. For each hop it finds, on the occupancy of the moment, which cells the
  unit's Catoms take and in which order (:mod:`catomnav.planner.placement_search`), tells each
  Catom its next cell (``Coordinate``, with a typed :class:`~.step.Step`) and hears when it got
  there (``CoordinateBack``); a Catom that cannot get past a fault tells it (``HopBlocked``, after
  ``closed_looks`` looks), and it stops the unit and tells the keeper the closed MM link;
* every **unit Catom** walks the legs it is told (:mod:`.leg`), one rotation per round, with the
  learned policy (``rl``: its own local view from ``NeighbourQuery``, asked where it has a choice
  to make; A* takes over a leg the policy fails) or with A* (``astar``), inside the boxes of the
  MMs of its hop. Each rotation is asked of the world, which carries out the round's rotations
  together under the Catom-level guard (no two movers in one cell or in each other's way, no
  moving pivot, the structure stays connected).

Knowledge (:mod:`.knowledge`): no firmware object reads the world. A Catom knows the plan's
initial shape, what its body tells it (its motions, who touches each of its connectors) and what
counted messages tell it: a unit Catom reports each motion to its leader (``MotionReport``), the
leader passes on to its Catoms on their way what they have not heard (``Positions``) and tells the
light keeper where its Catoms went, and the keeper tells each unit where other units' Catoms went
in and next to the MMs it holds (:mod:`.relay`).
Leaders search placements, and Catoms plan their legs, on that knowledge; what it gets wrong the
world's denials say, and faults it learns only from the world's denials. Messages are handled in
batches (what reached a Catom at the start of a round, then each wave of answers within it),
sorted by sender, so a run gives the same result whatever order a transport delivers a batch in.
The design and the measurements behind each rule: docs/reconfiguration.md.
"""

from .catom import ReconfigurationCatom
from .keeper import LightKeeper, Replan
from .knowledge import STAYING, Knowledge
from .leader import Action, ClosedLink, Hop, LightCall, Order, UnitLeader
from .leg import Leg, LegWalker
from .plan_setup import BOX, METHODS, ReconfigurationSetup, Unit, box_cells, direction_name
from .step import Placement, Segment, Step, borrowed, placements
from .tuning import ReconfigurationTuning

__all__ = [
    "BOX",
    "STAYING",
    "METHODS",
    "Action",
    "ClosedLink",
    "Hop",
    "Knowledge",
    "Leg",
    "LegWalker",
    "LightCall",
    "LightKeeper",
    "Order",
    "Placement",
    "ReconfigurationCatom",
    "ReconfigurationSetup",
    "ReconfigurationTuning",
    "Replan",
    "Segment",
    "Step",
    "Unit",
    "UnitLeader",
    "borrowed",
    "box_cells",
    "direction_name",
    "placements",
]
