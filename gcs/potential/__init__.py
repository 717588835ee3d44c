"""The paper's bifurcating potential field (Eqs. 1-8), in three dimensions.

This module owns the formation law and nothing else: the steering potential F^S (Eq. 6), the
pattern coordinate rho (Eq. 7), the repulsive potential F^R (Eq. 8), their analytic gradients,
the desired velocity field (Eqs. 1-3 extended to 3-D), the stationary points of F^S and its
bifurcation value of mu, and the moving formation centre. It knows no airframe, no radio and no
clock (time is passed in). The conversion of the velocity to commands (Eqs. 4-5) belongs to the
guidance module.

Frames and definitions
----------------------
Positions ``r_i`` are local NED metres **relative to the formation centre** (see "Moving
formation" below). With ``R = dcm(euler_deg)`` (Eq. 7, standard 3-2-1, ERRATA fix of element
(2,2)), ``[x', y', z'] = R r_i`` are the vehicle's coordinates in the rotated formation frame,
``l_i = sqrt(x'^2 + y'^2)`` and ``rho_i = T . [l_i, x'_i]`` (Eq. 7). ``T = [1 0]`` makes a ring
of radius ``rho_d`` (a cluster when ``rho_d = 0``), ``T = [0 1]`` a line ``x' = rho_d``.

- Eq. 6: ``F^S(rho) = C_h sqrt((rho - rho_d)^2 + 1) + mu C_e exp(-(rho - rho_d)^2 / L_e)``.
- Eq. 8: ``F^R_i = C_r sum_{j != i} exp(-|r_i - r_j| / L_r)``.
- Plane hold (an extension beyond the paper, ERRATA "3-D"; optional, named ``plane_hold``,
  default on): ``F^P_i = C_p sqrt(z'_i^2 + 1)``, the hyperbolic form of Eq. 6 with target 0 on
  z'. It holds vehicles in the rotated formation plane ``z' = 0``; without it nothing in F^S
  depends on z' and a tilted ring is only a cylinder. For a flat pattern (all Euler angles zero)
  it is altitude hold on the formation centre's altitude. ``C_p`` defaults to ``C_h``.
- Eqs. 1-3 in 3-D: ``v_i = -grad_i (F^S + F^R_i + F^P_i) + u_c (cos chi, sin chi, 0)`` with
  ``chi = course_deg`` (0 = north, 90 = east). The paper gives only v_x and v_y; the vertical
  component ``v_z = -dF/dz`` (NED, z down) is the natural 3-D extension (ERRATA "3-D"). As
  Eq. 1 says, only ``grad_i F^R_i`` enters (not the gradient of the fleet's total repulsive
  energy, which would be twice it); ``-grad`` pushes vehicles apart.

Ring spacing (an extension beyond the paper; ``Pattern.C_s``, default 0: off)
---------------------------------------------------------------------------
In the paper's field nothing but the repulsion spaces the vehicles along a ring, and at ring
spacings it is weak: three vehicles on a 20 m ring are 34.6 m apart, where Eq. 8's push is
``(C_r / L_r) exp(-s / L_r)``, 1e-5 m/s for paper-radio's C_r = 4, L_r = 3. Vehicles reach the
ring unevenly spaced and stay so for minutes; their centroid is then off the ring's centre, and
the formation's shape (``gcs/shape.py``, measured about the centroid) is off by up to 1.4 m
with no GPS error at all (``examples/paper-radio.toml`` with ``[gps] common_fraction = 1``,
seeds 1-3). ``ring_spacing_velocity`` adds, for a ring (T = [1 0], rho_d > 0), a velocity
along the ring from the angular gaps to each vehicle's neighbours, ``C_s l_i (g+ - g-) / 2``,
bounded at C_h as the steering term's pull is: a consensus on the angles whose only fixed point
is even spacing (its slowest mode decays at ``C_s (1 - cos(2 pi / n))``, 1.5 C_s for three
vehicles). It has no radial part and vanishes on an evenly spaced ring, so the ring, the
cluster and the line of Eqs. 6-8 are unchanged; the paper's literal field is ``C_s = 0``
(``examples/paper.toml``).

Singular points (documented convention)
---------------------------------------
- ``l_i = 0`` (a vehicle exactly on the formation axis): ``grad l`` is undefined; its in-plane
  part is taken as 0, the value a central finite difference gives there by symmetry (the T[1]
  x' part and the z' part are smooth and kept). For a pure ring (T = [1 0]) the axis is then
  an equilibrium of the in-plane flow: unstable when F^S decreases away from it (rho_d > 0 and
  mu < mu*: a cone-point maximum), the minimum for a cluster (rho_d = 0).
- ``|r_ij| = 0`` (two vehicles at the same point): the pair's gradient is undefined and is taken
  as 0, for the same reason. The pair still counts ``C_r`` in the potential (``exp(0) = 1``).

Stationary points and bifurcation (ERRATA "Bifurcation")
--------------------------------------------------------
``d2F^S/drho2`` at rho_d is ``C_h - 2 mu C_e / L_e``, so rho_d stops being a minimum at
``mu* = C_h L_e / (2 C_e)`` (``bifurcation_mu``); above it there are two minima at
rho_d +- delta and rho_d is a maximum. Finding of this implementation: when ``L_e > 2`` (both
paper figures) the pitchfork is *subcritical*. An outer min/max pair already appears at
``fold_mu = mu* sqrt(2/L_e) exp(1/2 - 1/L_e)`` (Fig. 2: 1.447, Fig. 3: 0.2846), so for
fold_mu < mu < mu* F^S has three minima, and at mu* the vehicles jump to rho_d +- delta with
delta well away from 0. "Exactly one minimum at rho_d" holds for mu < fold_mu. For L_e <= 2
the pitchfork is supercritical (delta grows from 0). ``stationary_points`` reports all of them.

Moving formation (ERRATA "Moving formation")
--------------------------------------------
u_c is a constant speed along the course, so the field is evaluated relative to a **virtual
leader**: a formation centre that moves at ``u_c`` along ``course_deg`` (``formation_centre``,
``advance_centre``). The field's ``-grad`` part is the velocity relative to that centre, and
``velocity_field`` returns it plus the centre's velocity, i.e. the desired velocity over ground.
Evaluating the field about a fixed point instead would pull a fixed-wing aircraft that must fly
at about 12.5 m/s back to that point.

Scale (repulsion)
-----------------
``velocity_field`` has three paths, chosen by n (thresholds measured with
tools/bench_potential.py):

- n <= 10: a plain-float loop with the exact all-pairs sum (numpy's per-call overhead would
  dominate; this is the per-guidance-update path of the paper's 3-vehicle scenario);
- n <= ``Pattern.all_pairs_max_n`` (default 40): the exact all-pairs sum, vectorised with
  broadcasting, free of KD-tree overhead;
- above: only pairs with ``|r_ij| <= r_c`` are summed, found with
  ``scipy.spatial.cKDTree.query_pairs`` and accumulated with ``numpy.bincount``.

Error bound of the cutoff against the full sum: each omitted pair has ``|r_ij| > r_c`` and so
contributes at most ``(C_r / L_r) exp(-r_c / L_r)`` to ``|grad_i F^R_i|`` and at most
``C_r exp(-r_c / L_r)`` to ``F^R_i``. Hence, with ``m_i`` the number of vehicles beyond ``r_c``
from vehicle i (``m_i <= n - 1``)::

    |grad error_i| <= m_i (C_r / L_r) exp(-r_c / L_r)
    |F^R error_i|  <= m_i  C_r        exp(-r_c / L_r)

``cutoff_error_bound`` returns these for given positions. Default cutoff rule
(``repulsion_cutoff_m=None``): ``r_c = L_r ln(C_r / (L_r tol))`` with ``tol =
Pattern.cutoff_tol_mps`` (default 1e-6 m/s per omitted pair), clamped below at ``L_r``. For the
paper's ``C_r = L_r = 2`` this is ``r_c = 2 ln(1e6) = 27.6 m``.
"""

from gcs.dcm import dcm
from gcs.potential.field import (
    advance_centre,
    formation_centre,
    ring_spacing_velocity,
    total_gradient,
    total_potential,
    velocity_field,
)
from gcs.potential.pattern import Pattern, PatternError, default_cutoff_m, pattern_frame, pattern_rho
from gcs.potential.repulsion import (
    CutoffBound,
    cutoff_error_bound,
    repulsive_gradient,
    repulsive_potential,
)
from gcs.potential.steering import (
    StationaryPoint,
    bifurcation_mu,
    fold_mu,
    stationary_points,
    steering_curvature,
    steering_potential,
    steering_slope,
)

__all__ = [
    "PatternError",
    "Pattern",
    "StationaryPoint",
    "CutoffBound",
    "dcm",
    "steering_potential",
    "steering_slope",
    "steering_curvature",
    "pattern_rho",
    "pattern_frame",
    "repulsive_potential",
    "repulsive_gradient",
    "total_potential",
    "total_gradient",
    "ring_spacing_velocity",
    "velocity_field",
    "cutoff_error_bound",
    "default_cutoff_m",
    "stationary_points",
    "bifurcation_mu",
    "fold_mu",
    "formation_centre",
    "advance_centre",
]
