"""One robot's avoidance from its own view (Section III-B): the triad rule of
``skyherd.abstraction.nullspace`` run on the robot's reference point and the anonymous positions it senses.

``SensedNeighbours`` is what a robot's range sensor (or the tracker, in the runtime) reports; it is one
kind of ``Neighbourhood`` that ``robot_step`` accepts. The simulator hands ``robot_step`` another kind, the
same rule evaluated once for the whole team (``skyherd.sim.team.TeamView``); a test checks that the two
agree robot by robot.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.abstraction import triad_kernel
from skyherd.abstraction.nullspace import SMALL_TEAM, AvoidanceConfig, avoidance_from_pairs, near_pairs

Array = NDArray[np.float64]


def _view(q_i: ArrayLike, neighbours: ArrayLike, config: AvoidanceConfig) -> Array:
    """The robot first, then the neighbours within ``config.radius`` (farther ones are ignored)."""
    q = np.asarray(q_i, dtype=float).reshape(1, 2)
    nb = np.asarray(neighbours, dtype=float).reshape(-1, 2)
    if nb.shape[0]:
        dd = nb - q
        nb = nb[(dd * dd).sum(axis=1) <= config.radius**2]
    return np.concatenate([q, nb])


@functools.cache
def _radius2(config: AvoidanceConfig) -> float:
    """The squared sensing radius, as ``_view`` forms it."""
    return float(config.radius**2)


def _own_rule(q_i: ArrayLike, neighbours: ArrayLike, config: AvoidanceConfig) -> tuple[Array, bool]:
    """(u^_i, in danger) of the robot first in its own view, by the team rule run on that view: for a view
    of up to ``SMALL_TEAM`` robots in one compiled call (``triad_kernel.own_view``, the same kernels on the
    same pairs in the same order), else through ``avoidance_from_pairs``."""
    kern = triad_kernel.kernels() if config.method == "triads" else None
    if kern is not None:
        qx, qy = np.asarray(q_i, dtype=float).reshape(2).tolist()
        nb = np.ascontiguousarray(neighbours, dtype=float).reshape(-1, 2)
        radius2 = _radius2(config)
        ux, uy, danger, done = kern["own_view"](qx, qy, nb, radius2, *config.kernel_numbers(), SMALL_TEAM)
        if done:
            return np.array([ux, uy]), bool(danger)
    view = _view(q_i, neighbours, config)
    if view.shape[0] < 2:
        return np.zeros(2), False
    res = avoidance_from_pairs(view, near_pairs(view, config), config, exact=True)
    return res.u_hat[0].copy(), bool(res.danger[0])


def robot_avoidance(q_i: ArrayLike, neighbours: ArrayLike, config: AvoidanceConfig) -> Array:
    """u^_i (2,) of one robot from its own reference point and the positions it senses (Eqs. 13-19).

    ``neighbours`` (K, 2) are the anonymous positions of the other robots within ``config.radius``
    (robots farther away are ignored). The robot runs the team rule on what it sees; every decision that
    involves it depends only on positions within ``required_sensing_radius``:

    * as a member of an acting pair (i, j): the pairs that touch i, j or their near neighbours lie
      within 3 R; the free candidates and their neighbours within rho + 1.5 R;
    * as a third: the pair's own two-hop neighbourhood within rho + 2.5 R; the competing candidates and
      their neighbours within 2 rho + R.
    """
    return _own_rule(q_i, neighbours, config)[0]


def in_danger(q_i: ArrayLike, neighbours: ArrayLike, config: AvoidanceConfig) -> bool:
    """Whether a robot senses a neighbour closer than D (Eq. 12; then its abstract term is limited)."""
    nb = np.asarray(neighbours, dtype=float).reshape(-1, 2)
    if nb.shape[0] == 0:
        return False
    dd = nb - np.asarray(q_i, dtype=float).reshape(2)
    return bool(np.any((dd * dd).sum(axis=1) < config.danger**2))


@dataclass(frozen=True)
class SensedNeighbours:
    """One robot's view: its reference point q (2,) and its neighbours' positions (K, 2)."""

    q: Array
    neighbours: Array

    def avoidance(self, config: AvoidanceConfig) -> tuple[Array, NDArray[np.bool_]]:
        """(u^_i (2,), in danger ()) from this view."""
        u_hat, danger = _own_rule(self.q, self.neighbours, config)
        return u_hat, np.asarray(danger)
