"""The boat-centred occupancy grid: rays, fused sensors, decay, scrolling, speckle, shallows."""

from __future__ import annotations

import math

import numpy as np

from onboard.mapping.grid import GridParameters, OccupancyGrid


def test_a_ray_clears_the_water_it_crosses_and_marks_its_hit():
    grid = OccupancyGrid()
    grid.integrate("sonar", (0.0, 0.0), hits=[(8.0, 0.0)])
    p = grid.probability()
    assert p[grid.index(8.0, 0.0)] > 0.6  # the hit
    assert p[grid.index(8.0, 0.6)] > 0.6  # and its neighbours
    assert p[grid.index(4.0, 0.0)] < 0.45  # the water before it is free
    assert p[grid.index(12.0, 0.0)] == 0.5  # behind it: unknown
    assert grid.blocked(8.0, 0.0) and not grid.blocked(3.0, 0.0)


def test_camera_and_sonar_evidence_add_up_and_a_free_ray_can_outvote_one_hit():
    grid = OccupancyGrid()
    grid.integrate("camera", (0.0, 0.0), hits=[(6.0, 6.0)])
    one = grid.log_odds()[grid.index(6.0, 6.0)]
    grid.integrate("sonar", (0.0, 0.0), hits=[(6.0, 6.0)])
    assert grid.log_odds()[grid.index(6.0, 6.0)] == 2 * one
    for _ in range(5):
        grid.integrate("sonar", (0.0, 0.0), misses=[(12.0, 12.0)])
    assert grid.probability()[grid.index(6.0, 6.0)] < 0.5


def test_rays_stop_at_the_maximum_range():
    grid = OccupancyGrid(GridParameters(max_range_m=10.0))
    grid.integrate("sonar", (0.0, 0.0), hits=[(15.0, 0.0)])
    assert grid.probability()[grid.index(15.0, 0.0)] == 0.5  # too far to believe
    assert grid.probability()[grid.index(9.0, 0.0)] < 0.5


def test_old_evidence_decays_towards_unknown():
    grid = OccupancyGrid(GridParameters(decay_per_s=0.1))
    grid.integrate("sonar", (0.0, 0.0), hits=[(5.0, 0.0)])
    before = grid.log_odds()[grid.index(5.0, 0.0)]
    grid.decay(10.0)
    assert grid.log_odds()[grid.index(5.0, 0.0)] == before * math.exp(-1.0)


def test_the_grid_scrolls_with_the_boat_and_obstacles_stay_put_in_the_world():
    grid = OccupancyGrid()
    grid.integrate("sonar", (0.0, 0.0), hits=[(5.0, 3.0)])
    total = grid.log_odds().sum()
    grid.follow(2.3, -1.2)  # the boat moved 4 cells east and 3 south
    assert grid.probability()[grid.index(5.0, 3.0)] > 0.6
    assert grid.log_odds().sum() == total  # nothing was lost in a small move
    grid.follow(100.0, 0.0)  # far away: everything fell off
    assert not grid.log_odds().any()


def test_a_shift_moves_everything_mapped_exactly_and_scrolling_still_works():
    grid = OccupancyGrid()
    grid.integrate("sonar", (0.0, 0.0), hits=[(5.0, 3.0)])
    before = grid.log_odds().copy()
    grid.shift(0.3, -1.1)  # the estimate the rock was placed from was pulled this far
    assert np.array_equal(grid.log_odds(), before)  # no resampling: the cells moved
    assert grid.occupied_at([(5.3, 1.9)])[0]
    assert grid.log_odds()[grid.index(5.3, 1.9)] == before[OccupancyGrid().index(5.0, 3.0)]
    grid.follow(20.0, 0.0)  # far enough to scroll 39 cells east: the rock stays put
    assert grid.occupied_at([(5.3, 1.9)])[0] and not grid.occupied_at([(5.0, 3.6)])[0]


def test_speckle_is_filtered_and_shallow_water_widens_the_margin():
    grid = OccupancyGrid()
    grid.layers["camera"][grid.index(5.0, 5.0)] = 3.0  # a lone cell: speckle
    assert not grid.obstacles().any()
    grid.integrate("sonar", (0.0, 0.0), hits=[(-6.0, 2.0)])
    deep, shallow = grid.obstacles(depth_m=5.0), grid.obstacles(depth_m=0.8)
    assert deep.any() and shallow.sum() > deep.sum() and np.all(shallow >= deep)


def _face(grid: OccupancyGrid, centre: tuple[float, float], radius: float) -> None:
    """The sonar sweeping the face of a round rock turned towards a boat at the origin."""
    bearing = math.atan2(centre[1], centre[0])
    for a in np.linspace(-0.12, 0.12, 15):
        ux, uy = math.cos(bearing + a), math.sin(bearing + a)
        # Where a ray from the origin meets the circle first.
        b = ux * centre[0] + uy * centre[1]
        disc = b * b - (centre[0] ** 2 + centre[1] ** 2 - radius**2)
        if disc < 0:
            continue
        r = b - math.sqrt(disc)
        grid.integrate("sonar", (0.0, 0.0), hits=[(r * ux, r * uy)])


def test_what_only_the_sonar_sees_is_taken_as_deep_as_it_is_wide():
    """A shallow rock (the camera sees open water over it) seen on its face: it is marked
    as deep behind the face as the face is wide, so a boat passing it does not cut across
    its unseen flank (shallow_rock seed 2017: 0.08 m from it, then 0.84 m). Seen by the
    camera as well (a rock above the water), only the usual metre behind the face."""
    centre, radius = (12.0, 0.0), 2.0
    submerged = OccupancyGrid()
    submerged.integrate("camera", (0.0, 0.0), misses=[(20.0, y) for y in np.linspace(-4, 4, 30)])
    _face(submerged, centre, radius)
    above = OccupancyGrid()
    above.integrate("camera", (0.0, 0.0), hits=[(10.0, y) for y in np.linspace(-1.5, 1.5, 12)])
    _face(above, centre, radius)
    behind = (12.5, 0.0)  # 2.5 m behind the face, inside the rock
    assert submerged.occupied_at([behind])[0]
    assert not above.occupied_at([behind])[0]
    # Not further than the rock is wide: the water beyond it stays unknown.
    assert not submerged.occupied_at([(15.5, 0.0)])[0]
