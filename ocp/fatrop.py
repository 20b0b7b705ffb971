"""fatrop, the structure-exploiting interior-point solver in the CasADi wheel, on the
stage-ordered transcription (an option of ``ocp.solver.solve``: ``solver="fatrop"``).

fatrop factors the KKT system by a Riccati recursion over the stages of an optimal-control
problem; CasADi's interface finds the stages itself (``structure_detection="auto"``) when
the variables and constraints come stage by stage, which ``transcribe(..., order="stage")``
lays out (:func:`ocp.collocation.stage_order`). The interface has no options for
user derivatives, but it asks its oracle for Functions by name, and nlpsol's generic
``cache`` option pre-fills that lookup: the transcription's own assembled derivatives
(``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``: fatrop's signatures, a full symmetric
Hessian and the gradient of the Lagrangian) go in there, so fatrop differentiates nothing
itself (measured: 6x less time per iteration than letting CasADi differentiate the NLP).

Against it (measured on the benchmark problem, see the README): its set-up time grows
like N² (CasADi builds its block sparsities entry by entry), CasADi passes it no
multipliers (no dual warm start), it does not scale the NLP, its default barrier start
mu_init = 0.1 leads to another local optimum of the benchmark (hence FatropOptions'
1e-3), it has no iteration callback (Ctrl-C is seen only when it returns) and Legendre
collocation does not fit its stage structure. Ipopt stays the default.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import casadi as ca
import numpy as np

from ocp.collocation import Transcription

SUCCESS_STATUS: str = "Solve_Succeeded"
"""Solution.status of a fatrop run that converged (fatrop's return code 0)."""
MAX_ITER_STATUS: str = "Maximum_Iterations_Exceeded"
"""Solution.status of a fatrop run stopped at its iteration limit."""


@dataclass(frozen=True)
class FatropOptions:
    """Every fatrop option used.

    Attributes:
        tol: overall convergence tolerance (as Ipopt's).
        constr_viol_tol: constraint violation tolerance (nondimensional).
        mu_init: initial barrier parameter. fatrop's default 0.1 ends 0.66 % higher on the
            benchmark problem (another local optimum); 1e-3 reaches Ipopt's.
        max_iter: iteration limit.
        print_level: verbosity (0 is silent).
    """

    tol: float = 1e-8
    constr_viol_tol: float = 1e-9
    mu_init: float = 1e-3
    max_iter: int = 3000
    print_level: int = 0

    def nlpsol_options(self, tr: Transcription) -> dict[str, Any]:
        """Options dict for ``casadi.nlpsol(..., 'fatrop', opts)`` on the stage-ordered ``tr``."""
        if tr.stage_derivatives is None:
            raise ValueError("fatrop needs a stage-ordered transcription (transcribe(..., order='stage'))")
        return {
            "structure_detection": "auto",
            "equality": (np.asarray(tr.lbg) == np.asarray(tr.ubg)).tolist(),
            "expand": False,
            "cache": dict(tr.stage_derivatives),
            "print_time": False,
            "fatrop": asdict(self),
        }


def build(tr: Transcription, options: FatropOptions = FatropOptions()) -> ca.Function:
    """The fatrop nlpsol of the stage-ordered ``tr``."""
    return ca.nlpsol("ocp_fatrop", "fatrop", tr.nlp, options.nlpsol_options(tr))


def status_of(stats: dict[str, Any], options: FatropOptions) -> str:
    """A Solution status from fatrop's stats: SUCCESS_STATUS, MAX_ITER_STATUS, or
    "fatrop_failed: <CasADi's unified status> (code n)"."""
    if bool(stats.get("success")):
        return SUCCESS_STATUS
    if int(stats.get("iter_count", -1)) >= options.max_iter:
        return MAX_ITER_STATUS
    return f"fatrop_failed: {stats.get('unified_return_status', 'unknown')} (code {stats.get('return_status')})"


__all__ = ["FatropOptions", "MAX_ITER_STATUS", "SUCCESS_STATUS", "build", "status_of"]
