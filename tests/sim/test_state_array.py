"""The dense cell states the motion rules read: a search's what-if reading leaves them as it found them."""

from __future__ import annotations

import itertools

from hypothesis import given
from hypothesis import strategies as st

from catomnav.sim.lattice import Grid
from catomnav.sim.motion_rules import EMPTY, OCCUPIED
from catomnav.sim.world import StateArray

CELLS = list(itertools.product(range(3), range(3), range(3)))
cells = st.lists(st.sampled_from(CELLS), unique=True)


@given(st.sets(st.sampled_from(CELLS)), cells, cells)
def test_a_what_if_reading_shows_the_cells_asked_for_and_restores_the_states_after(taken, filled, emptied):
    emptied = [c for c in emptied if c not in filled]
    states = StateArray(Grid((3, 3, 3)))
    for cell in taken:
        states.set(cell, OCCUPIED)
    before = states.flat.copy()
    with states.reading(occupied=filled, empty=emptied):
        assert all(states.get(c) == OCCUPIED for c in filled)
        assert all(states.get(c) == EMPTY for c in emptied)
        others = [c for c in CELLS if c not in filled and c not in emptied]
        assert all(states.get(c) == (OCCUPIED if c in taken else EMPTY) for c in others)
    assert (states.flat == before).all()
