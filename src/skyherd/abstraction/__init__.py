"""The abstraction of Section II-B: five numbers for a team of any size.

a = (mu_x, mu_y, theta, s1, s2): the team's mean, the orientation of its spanning ellipse and the two
shape variances. Everything here is pure, vectorised numpy, used by the aerial robot (to estimate a),
by every ground robot (to evaluate its own law) and by the simulator (all robots at once).
"""

from skyherd.abstraction.ellipse import (
    abstract_error,
    from_covariance,
    nearest_representative,
    to_covariance,
    wrap_half_pi,
)
from skyherd.abstraction.field import (
    field_matrix,
    solve_symmetric_lyapunov,
    velocity_field,
    velocity_field_lyapunov,
)
from skyherd.abstraction.phi import MIN_ROBOTS, abstract_state, covariance, jacobian, team_statistics

__all__ = [
    "MIN_ROBOTS",
    "abstract_error",
    "abstract_state",
    "covariance",
    "field_matrix",
    "from_covariance",
    "jacobian",
    "nearest_representative",
    "solve_symmetric_lyapunov",
    "team_statistics",
    "to_covariance",
    "velocity_field",
    "velocity_field_lyapunov",
    "wrap_half_pi",
]
