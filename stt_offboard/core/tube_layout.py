"""The compiled tube's vectors (the bottom layer of the kernel): where each parameter, state,
result and flag lives, the status codes, and the one disk-cache stamp the tube's kernel
modules share.

The kernel is layered (issue 20): tube_layout → tube_geometry (norms, distances d̂_j, radius
(9)/(15), activation, tangents v_j and side directions) → tube_obstacles (shapes, value
screen, speed bounds, the workspace faces) → tube_dynamics (avoidance term of (6)-(7), the
vehicle-mode limits) → tube_certificate (sub-step rule and acceptance, last resort, the
certificate numbers) → tube_kernel (the stateful entry points step / sample / rollouts) →
tube.py. Each imports only layers to its left and the modules under them all (types, _jit,
tube_constants, workspace, validation); tests/core/test_layers.py checks that order.

The tube's constants (``_GAP_FLOOR_M`` ...) are imported from tube_constants.py and passed in
the parameter vector at run time (not frozen into the compiled code), so the on-disk cache
can never hold stale constants. State in/out is plain arrays/scalars; tube.py builds the
TubeSample / TubeCertificate dataclasses.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from stt_offboard.core import tube_constants as T
from stt_offboard.core.workspace import _EPS_CAP_M

# ---- parameter vector layout (param_vector) ----
P_RHO_MIN = 0
P_RHO_MAX = 1
P_NU = 2
P_CUTOFF = 3
P_K2 = 4
P_K3 = 5
P_FRAC = 6
P_STAY = 7
P_DACT = 8
P_VMAX = 9
P_INFLATE = 10
P_AMAX = 11  # NaN: no acceleration limit (centre_accel_max_mps2 None, or paper mode)
P_P = 12  # k1·t_c
P_TC = 13
P_MAXSUB = 14
P_VEHICLE = 15
P_GAP_FLOOR = 16
P_DIST_FLOOR = 17
P_GOAL_FLOOR = 18
P_KEEP_SIN = 19
P_DEG_SIN = 20
P_MAX_HALV = 21
P_FALLBACK_SPEED = 22
P_T_EPS = 23
P_PRUNE_MIN = 24
P_SKIP = 25
P_RELW = 26  # tangent_relative_weight (0 in paper mode)
P_REL_FULL = 27  # tube._REL_SPEED_FULL_MPS
P_REL_MIN = 28  # tube._REL_MIN_NORM
P_DACT_W = 29  # activation distance of the workspace faces (ids < 0; = P_DACT without X)
P_DACT_MAX = 30  # max(P_DACT, P_DACT_W): the one-distance screens (nothing active beyond)
P_WS = 31  # 1: the tube has a workspace X (workspace.Walls; faces added in _augment)
P_WALL_R = 32  # wall_virtual_radius_m
P_WALL_REACH = 33  # Walls._reach
P_WALL_EPS_CAP = 34  # workspace._EPS_CAP_M
P_SIDE_LABEL = 35  # side label of the look-ahead (T14; 0 = none), set by set_side / rollout
P_SIDE_BIAS = 36  # its weight λ
P_STIFF = 37  # stiffness_step_factor (T15; 0 = off)
P_LEN = 38
# ---- state vector (state_vector): the parameters, then η, σ, σ̇ state, tick velocity, X's
# lo and hi, n each: η at P_LEN, σ at P_LEN + n, σ̇ at P_LEN + 2n, tick velocity at
# P_LEN + 3n, lo at P_LEN + 4n, hi at P_LEN + 5n (0 without a workspace) ----
_NVEC = 6

# ---- status codes ----
OK = 0
ERR_VALUES = 1  # obstacle values: tube.py's _kernel_error raises the entry's message
ERR_DIST = 2  # non-finite distances at out[S_TAU]: tube.py's _kernel_error raises
ERR_CENTRE = 3  # centre became non-finite: the candidate is in `centre`
ERR_SHAPE = 4  # obstacle array shapes: tube.py's _kernel_error raises the entry's message
ERR_CAPACITY = 5  # the v_j memory buffers are smaller than the obstacle count: grow, retry
ERR_IDS = 6  # a negative obstacle id with a workspace: tube.py raises workspace.py's error
# (internal, never returned to tube.py) the fast path did not take the tick
NOT_TAKEN = -1

# ---- out vector layout: 5 n-vectors, then scalars at 5n + S_* ----
S_RHO = 0
S_DMIN = 1
S_NSUB = 2
S_FLAGS = 3
S_ACTIVE = 4
S_NEAR = 5
S_TAU = 6
S_MEMK = 7
S_LEN = 8
F_EXHAUSTED = 1
F_LIMITED = 2
F_FALLBACK = 4
F_ACCEL_LIMITED = 8
F_OVERRIDDEN = 16


def param_vector(params: object, t_c: float, walls: object | None = None) -> np.ndarray:
    """The float64 parameter vector of the kernels, built once per tube (tube.py constants
    included, see the module docstring). ``walls``: the tube's workspace.Walls, or None."""
    p = params
    vehicle = p.mode == "vehicle"  # type: ignore[attr-defined]
    a_c = p.centre_accel_max_mps2  # type: ignore[attr-defined]
    out = np.zeros(P_LEN)
    out[P_RHO_MIN] = p.rho_min_m  # type: ignore[attr-defined]
    out[P_RHO_MAX] = p.rho_max_m  # type: ignore[attr-defined]
    out[P_NU] = p.nu_per_m  # type: ignore[attr-defined]
    out[P_CUTOFF] = p.radius_cutoff_extra_m  # type: ignore[attr-defined]
    out[P_K2] = p.k2  # type: ignore[attr-defined]
    out[P_K3] = p.k3  # type: ignore[attr-defined]
    out[P_FRAC] = p.substep_gap_fraction  # type: ignore[attr-defined]
    out[P_STAY] = p.stay_gain_per_s  # type: ignore[attr-defined]
    out[P_DACT] = T._activation(p)  # type: ignore[arg-type]
    out[P_VMAX] = p.centre_speed_max_mps if vehicle else math.inf  # type: ignore[attr-defined]
    out[P_INFLATE] = T._inflation(p)  # type: ignore[arg-type]
    out[P_AMAX] = float(a_c) if (vehicle and a_c is not None) else math.nan
    out[P_P] = p.k1 * t_c  # type: ignore[attr-defined]
    out[P_TC] = t_c
    out[P_MAXSUB] = p.max_substeps  # type: ignore[attr-defined]
    out[P_VEHICLE] = 1.0 if vehicle else 0.0
    out[P_GAP_FLOOR] = T._GAP_FLOOR_M
    out[P_DIST_FLOOR] = T._DIST_FLOOR_M
    out[P_GOAL_FLOOR] = T._GOAL_FLOOR_M
    out[P_KEEP_SIN] = T._KEEP_SIDE_SIN
    out[P_DEG_SIN] = T._DEGENERATE_SIN
    out[P_MAX_HALV] = T._MAX_HALVINGS
    out[P_FALLBACK_SPEED] = T._PAPER_FALLBACK_SPEED_MPS
    out[P_T_EPS] = T._T_EPS_S
    out[P_PRUNE_MIN] = T._PRUNE_MIN
    out[P_SKIP] = T._FAST_PATH_SKIP_M
    out[P_RELW] = p.tangent_relative_weight if vehicle else 0.0  # type: ignore[attr-defined]
    out[P_STIFF] = p.stiffness_step_factor  # type: ignore[attr-defined]
    out[P_REL_FULL] = T._REL_SPEED_FULL_MPS
    out[P_REL_MIN] = T._REL_MIN_NORM
    out[P_DACT_W] = out[P_DACT] if walls is None else p.wall_activation_distance_m  # type: ignore[attr-defined]
    out[P_DACT_MAX] = max(out[P_DACT], out[P_DACT_W])
    if walls is not None:
        out[P_WS] = 1.0
        out[P_WALL_R] = walls._r  # type: ignore[attr-defined]
        out[P_WALL_REACH] = walls._reach  # type: ignore[attr-defined]
        out[P_WALL_EPS_CAP] = _EPS_CAP_M
    return out


def state_vector(params: object, t_c: float, eta: np.ndarray, sigma: np.ndarray,
                 cvel: np.ndarray, velocity: np.ndarray, walls: object | None = None
                 ) -> np.ndarray:
    """The kernels' state vector: param_vector, η, σ, σ̇ state, tick velocity, X's lo, hi."""
    n = eta.shape[0]
    lo = np.zeros(n) if walls is None else walls._lo  # type: ignore[attr-defined]
    hi = np.zeros(n) if walls is None else walls._hi  # type: ignore[attr-defined]
    return np.concatenate([param_vector(params, t_c, walls), eta, sigma, cvel, velocity,
                           lo, hi])


# ---- the shared disk-cache stamp ----
# numba's cache (cache=True) keys a kernel's compiled code on the hash of the ONE source file
# that defines it, but the code it stores has its callees compiled in: with the kernel split
# over several files, an edit of tube_geometry.py would leave tube_step's cached code (and
# every other caller's) stale. So every kernel of these modules is stamped with the hash of
# all of them: an edit of any one recompiles the tube's kernels, as when they were one file.
KERNEL_FILES = ("tube_layout.py", "tube_geometry.py", "tube_obstacles.py",
                "tube_dynamics.py", "tube_certificate.py", "tube_kernel.py")


def layer_stamp(core_dir: Path | None = None) -> tuple[str, bytes]:
    """sha256 over the tube's kernel files (in KERNEL_FILES order) in ``core_dir`` (default:
    this package's)."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent if core_dir is None else core_dir
    for name in KERNEL_FILES:
        h.update(name.encode())
        h.update((here / name).read_bytes())
    return ("stt_offboard tube kernel layers", h.digest())


_STAMP: tuple[str, bytes] | None = None
_WARNED = False


class _NoDiskCache:
    """A dispatcher's cache that never loads or saves (numba's NullCache interface): the
    fallback when the stamp cannot be set, so a kernel recompiles rather than runs stale."""

    cache_path = None

    def load_overload(self, sig: Any, target_context: Any) -> None:
        return None

    def save_overload(self, sig: Any, cres: Any) -> None:
        return None

    def enable(self) -> None:
        return None

    def disable(self) -> None:
        return None

    def flush(self) -> None:
        return None


def share_cache_stamp(namespace: dict[str, Any], stamp: tuple[str, bytes] | None = None
                      ) -> int:
    """Give every numba kernel defined in ``namespace`` (a module's globals) ``stamp``
    (default: the layers' layer_stamp(), see above); returns how many were stamped. Call at
    the end of each kernel module, before any kernel runs. Without numba (plain functions), or
    with caching off, there is nothing to stamp.

    The stamp lives in numba internals: ``dispatcher._cache._cache_file._source_stamp`` (the
    IndexDataCacheFile that compares it with the index's stamp before loading; numba/core/
    caching.py, read for 0.68.1 and unchanged since the index file's introduction). Where a
    numba version lacks it, the kernel's disk cache is switched off (one warning): it then
    compiles at every start, which is slow but never stale."""
    global _STAMP, _WARNED
    if stamp is None:
        if _STAMP is None:
            _STAMP = layer_stamp()
        stamp = _STAMP
    module = namespace.get("__name__")
    count = 0
    for obj in list(namespace.values()):
        if getattr(obj, "py_func", None) is None or getattr(obj, "__module__", None) != module:
            continue  # not a numba dispatcher of this module
        cache = getattr(obj, "_cache", None)
        if cache is not None and type(cache).__name__ in ("NullCache", "_NoDiskCache"):
            continue  # no disk cache (cache=False): nothing can go stale
        cache_file = getattr(cache, "_cache_file", None)
        if cache_file is not None and hasattr(cache_file, "_source_stamp"):
            cache_file._source_stamp = stamp
            count += 1
            continue
        obj._cache = _NoDiskCache()
        if not _WARNED:
            _WARNED = True
            warnings.warn("stt_offboard: this numba has no cache source stamp where "
                          "tube_layout.share_cache_stamp expects it; the tube's kernels are "
                          "not cached on disk (compiled at every start)", RuntimeWarning,
                          stacklevel=2)
    return count
