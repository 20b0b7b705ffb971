"""`python -m models`: the model's key figures and its checks against the paper, one line each."""

from __future__ import annotations

import math
import warnings

import numpy as np

from models.linearize import kalman_minor_SI, linearise, paper_kalman_minor_SI
from models.params import AlignedRestWarning, SwimmerParams
from models.swimmer import build_model

CHECK_GRID = 121
"""Points per axis of the grid of (−π, π)² used for the one-line checks."""


def main() -> None:
    p = SwimmerParams.paper()
    sc = p.scales
    model = build_model(p)
    a = np.linspace(-math.pi, math.pi, CHECK_GRID)[1:-1]
    A1, A2 = np.meshgrid(a, a, indexing="ij")
    pts = np.vstack([A1.ravel(), A2.ravel()])
    Ms = np.array(model.M.map(pts.shape[1])(pts)).reshape(model.nx, -1, model.nx).transpose(1, 0, 2)
    D = np.array(model.D.map(pts.shape[1])(pts)).ravel()
    away = np.hypot(pts[0], pts[1]) > 0.5
    lin = linearise(model)
    relax = np.sort(1.0 / np.abs(np.linalg.eigvals(lin.A[3:, 3:]).real))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AlignedRestWarning)
        lin0 = linearise(build_model(SwimmerParams.paper(0.0)))
    print("Bent 3-link magnetic swimmer, paper's Table values, alpha0 = %.4f rad" % p.rest_angles_rad[1])
    print(f"  time scale tau = eta l^3 / kappa      = {sc.time_s * 1e6:.3f} us")
    print(f"  field scale H0 = kappa / M1           = {sc.field_mT:.2f} mT")
    print(f"  velocity scale l / tau                = {sc.velocity_um_per_s / 1e3:.1f} mm/s")
    print(f"  shape relaxation times                = {relax[0]:.3f} tau, {relax[1]:.3f} tau")
    print(f"  D at rest (0, alpha0)                 = {float(model.D(p.rest_angles_rad)):.4f} D0")
    print(f"  check det M < 0 on the grid           : max det = {np.linalg.det(Ms).max():.3e}  "
          f"{'ok' if np.all(np.linalg.det(Ms) < 0) else 'FAILED'}")
    print(f"  check D = 0 only at (0, 0)            : D(0,0) = {abs(float(model.D([0, 0]))):.1e}, "
          f"min D with |alpha| > 0.5 = {D[away].min():.3e} (near the folded shapes, |alpha_i| -> pi)")
    print(f"  check Pi2 rank at alpha0 = {p.rest_angles_rad[1]:.3f}       : {lin.pi2_rank} "
          f"(singular values {lin.pi2_singular_values[0]:.3f}, {lin.pi2_singular_values[1]:.3f})")
    print(f"  check closed-form minor (proof, L = l): model / paper = "
          f"{kalman_minor_SI(p) / paper_kalman_minor_SI(p):+.12f} (-1: restoring springs)")
    print(f"  check Pi2 rank at alpha0 = 0          : {lin0.pi2_rank} (first Kalman row zero: "
          f"{'yes' if np.all(np.abs(lin0.kalman[0]) < 1e-12) else 'NO'})")


if __name__ == "__main__":
    main()
