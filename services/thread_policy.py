"""How many threads numpy's BLAS and OpenCV may use, per kind of process.

SURF makes many small matrix products and OpenCV calls on a 640x480 frame. Measured on
the 2-core machine (``benchmarks/surf.py``'s frame, median, load average 3.6-5.0 from
other jobs): ``Surf.detectAndCompute`` takes 37-55 ms of CPU for about the same wall
time with one BLAS thread, and 139-190 ms of CPU (199-419 ms wall) with OpenBLAS's
default of one thread per core, which spin-wait between the small products; OpenCV's
own threads buy a few per cent of wall time for much more CPU. On two cores that CPU is
taken from the GUI and the simulator. For the simulator's render + JPEG encode (2.0-2.2
ms CPU a frame) and the console's tracking step (flow both ways and a homography, 200
points: 9.7-10.7 ms CPU), one or two OpenCV or BLAS threads measured the same within
noise (load average 35 from other jobs), so extra threads would only oversubscribe the
cores. Every process of the product runs with one BLAS thread and one OpenCV thread:

=========== ====== ======= ==================================================
role         BLAS  OpenCV  why
=========== ====== ======= ==================================================
vision         1      1    SURF's small products; the identification process
console        1      1    the GUI process: decode, tracking, drawing
headless       1      1    teach / identify / pick / accuracy / calibrate
sim            1      1    the simulator's renderer shares the two cores
=========== ====== ======= ==================================================

Two ways of setting it, both used: :func:`child_env` gives the environment variables
that OpenBLAS and OpenMP read when numpy loads (for a child process, so the pools are
never made larger), and :func:`apply` limits the pools already loaded in this process
with threadpoolctl and sets ``cv2.setNumThreads``. :func:`in_force` reports what the
pools really use (the vision process answers it when asked, see
``services.vision.remote``).

OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE, which some machines set, are left as they are.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["ThreadPolicy", "POLICIES", "apply", "check", "child_env", "in_force",
           "ThreadPolicyError"]

#: What OpenBLAS, OpenMP and MKL read at load time.
_ENV_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class ThreadPolicyError(ValueError):
    """An unknown role or a policy that is not in force; the message says which."""


@dataclass(frozen=True)
class ThreadPolicy:
    """Threads of numpy's BLAS and of OpenCV for one kind of process."""

    blas: int
    opencv: int


POLICIES: dict[str, ThreadPolicy] = {
    "vision": ThreadPolicy(blas=1, opencv=1),
    "console": ThreadPolicy(blas=1, opencv=1),
    "headless": ThreadPolicy(blas=1, opencv=1),
    "sim": ThreadPolicy(blas=1, opencv=1),
}


def _policy(role: str) -> ThreadPolicy:
    try:
        return POLICIES[role]
    except KeyError:
        raise ThreadPolicyError(f"no thread policy for role {role!r}; roles: "
                                f"{sorted(POLICIES)}") from None


def child_env(role: str, env: dict | None = None) -> dict:
    """``env`` (default: this process's) with the BLAS thread variables of ``role``."""
    p = _policy(role)
    out = dict(os.environ if env is None else env)
    for v in _ENV_VARS:
        out[v] = str(p.blas)
    return out


def apply(role: str) -> dict:
    """Put ``role``'s policy in force in this process; returns :func:`in_force`.

    The environment variables are set too, so that child processes and a BLAS library
    loaded later follow the policy.
    """
    import cv2
    from threadpoolctl import threadpool_limits

    p = _policy(role)
    for v in _ENV_VARS:
        os.environ[v] = str(p.blas)
    threadpool_limits(limits=p.blas, user_api="blas")  # a call, not a block: it stays
    threadpool_limits(limits=p.blas, user_api="openmp")
    cv2.setNumThreads(p.opencv)
    state = in_force()
    state["role"] = role
    return state


def in_force() -> dict:
    """What this process runs with: each BLAS/OpenMP pool's threads and OpenCV's.

    Returns
    -------
    dict
        ``{"blas": [{"library": path, "api": "openblas", "threads": n}, ...],
        "opencv": n, "pid": pid}``.
    """
    import cv2
    from threadpoolctl import threadpool_info

    pools = [{"library": os.path.basename(i.get("filepath", "")),
              "api": i.get("internal_api", ""), "user_api": i.get("user_api", ""),
              "threads": int(i.get("num_threads", 0))} for i in threadpool_info()]
    return {"blas": pools, "opencv": int(cv2.getNumThreads()), "pid": os.getpid()}


def check(role: str, state: dict | None = None) -> None:
    """Raise :class:`ThreadPolicyError` unless ``role``'s policy is in force."""
    p = _policy(role)
    state = in_force() if state is None else state
    wrong = [f"{b['library']} has {b['threads']}" for b in state["blas"]
             if b["user_api"] == "blas" and b["threads"] != p.blas]
    if state["opencv"] != p.opencv:
        wrong.append(f"OpenCV has {state['opencv']}")
    if wrong:
        raise ThreadPolicyError(f"thread policy {role!r} (BLAS {p.blas}, OpenCV {p.opencv}) "
                                f"not in force in pid {state['pid']}: " + "; ".join(wrong))
