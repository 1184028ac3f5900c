"""The FCC lattice: neighbour tables, parity, world coordinates."""

from hypothesis import given
from hypothesis import strategies as st

from catomnav.sim.lattice import (
    DIRECTION_VECTORS,
    N_DIRECTIONS,
    SECOND_RING_OFFSETS,
    Grid,
    are_adjacent,
    cell_at,
    direction_to,
    neighbour,
    neighbours,
    opposite,
    second_ring,
    world_position,
)

cells = st.tuples(st.integers(-50, 50), st.integers(-50, 50), st.integers(-50, 50))
directions = st.integers(0, N_DIRECTIONS - 1)


@given(cells, directions)
def test_neighbour_relation_is_symmetric_in_both_parities(cell, d):
    other = neighbour(cell, d)
    assert neighbour(other, opposite(d)) == cell
    assert direction_to(other, cell) == opposite(d)


@given(cells)
def test_every_cell_has_twelve_distinct_neighbours_at_one_block_distance(cell):
    around = neighbours(cell)
    assert len(set(around)) == 12
    x0, y0, z0 = world_position(cell, 1.0)
    for other in around:
        x, y, z = world_position(other, 1.0)
        assert abs(((x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2) ** 0.5 - 1.0) < 1e-9


@given(cells, directions)
def test_direction_world_vector_is_the_same_in_both_parities(cell, d):
    a, b = world_position(cell, 1.0), world_position(neighbour(cell, d), 1.0)
    assert all(abs((b[k] - a[k]) - DIRECTION_VECTORS[d][k]) < 1e-9 for k in range(3))


@given(cells, st.floats(1.0, 40.0))
def test_cell_to_world_and_back_is_the_identity(cell, size):
    assert cell_at(world_position(cell, size), size) == cell


@given(cells)
def test_second_ring_cells_are_at_square_face_distance_and_not_adjacent(cell):
    x0, y0, z0 = world_position(cell, 1.0)
    for other in second_ring(cell):
        assert not are_adjacent(cell, other)
        x, y, z = world_position(other, 1.0)
        assert abs(((x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2) ** 0.5 - 2**0.5) < 1e-9
    assert len(SECOND_RING_OFFSETS) == 6


def test_odd_layers_are_shifted_by_half_a_module():
    assert world_position((0, 0, 0)) == (5.0, 5.0, world_position((0, 0, 0))[2])
    assert world_position((0, 0, 1))[:2] == (10.0, 10.0)


def test_grid_contains_exactly_its_box():
    grid = Grid((3, 4, 5))
    assert grid.contains((0, 0, 0)) and grid.contains((2, 3, 4))
    assert not grid.contains((3, 0, 0)) and not grid.contains((0, -1, 0))
    assert sum(1 for _ in grid.cells()) == grid.n_cells == 60
