"""The compiled path of the offline simulator: numba compiles the sweeps' loop
(:func:`pam_control.core.sim.sweep.run`) and the kernel functions it calls from their own
source, once, and keeps the machine code on disk.

Optional: with numba absent (``pip install pam_control[fast]`` adds it; rosdep key
``python3-numba``) or unusable, :func:`runners` says why and the simulator runs the pure
path. ``PAM_CONTROL_ENGINE=pure`` asks for the pure path everywhere (a process pool's workers
and Dask's inherit it).

The cache: ``$PAM_CONTROL_CACHE`` or ``$XDG_CACHE_HOME/pam_control`` (``~/.cache/pam_control``),
in a directory named by a hash of the kernel modules' sources and numba's version, so an edit
of any kernel function, or another numba, compiles afresh and never loads stale code. The first
run compiles (seconds: benchmarks/bench_core.py prints it); an unwritable cache compiles in
each process instead, and says so. A read-only install (a colcon install space, a wheel in
site-packages) is never written to.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import warnings
from pathlib import Path
from typing import Any, Callable

from pam_control.core.control import baselines, controller, limits, observer, recoverable
from pam_control.core.plant import integrators, model, reference, rig
from pam_control.core.sim import sweep

#: the kernel functions the loop calls, by module: numba compiles each where the loop calls it
KERNELS: tuple[Callable[..., Any], ...] = (
    controller.psi_sgn, controller.limit, controller.box, controller.law_evaluate,
    controller.lead_inverse, controller.lead_output, controller.stop_operators,
    controller.law_derivatives, controller.region_of, recoverable.region_tuple,
    recoverable.margin, integrators.rk4_plant, model.sat, model.eta, model.linear_deriv,
    model.physical_deriv, model.physical_factors, model.linear_factors,
    model.hysteresis_update, model.end_stops, rig.dead_zone, rig.valve_command,
    rig.friction_level, rig.rig_deriv, rig.rk4_rig, rig.valve_piece, rig.valve_integrate,
    rig.encoder_reading, rig.encoder_count, limits.clamp, reference.reference_at,
    reference.ref_sin, reference.ref_exp, reference.ref_step, reference.ref_chirp,
    reference.ref_sum, reference.ref_constant, limits.first_excursion, baselines.pid_step,
    sweep.law_sample, sweep.pid_sample, sweep.measured, sweep.rig_period, observer.observe,
    sweep.run,
    *(fn for _, fn, _ in model._TERMS))
_MODULES = (baselines, controller, limits, observer, recoverable, integrators, model, reference,
            rig, sweep)

_state: dict[str, Any] = {}


def cache_dir() -> Path:
    """Where the compiled code is kept (see the module docstring)."""
    import numba
    base = os.environ.get('PAM_CONTROL_CACHE') or os.path.join(
        os.environ.get('XDG_CACHE_HOME') or os.path.expanduser('~/.cache'), 'pam_control')
    h = hashlib.sha256(numba.__version__.encode())
    for m in _MODULES:
        h.update(inspect.getsource(m).encode())
    return Path(base) / f'numba-{h.hexdigest()[:16]}'


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f'.probe-{os.getpid()}'
        probe.write_text('')
        probe.unlink()
        return True
    except OSError:
        return False


def loaded() -> bool:
    """Whether this process has loaded the compiled loop (:func:`runners` ran, and found it)."""
    return _state.get('result', (None,))[0] is not None


def runners() -> tuple[tuple[Callable[..., Any], Callable[..., Any]] | None, str]:
    """The compiled (linear, physical) entry points of the loop, and what path runs: (None,
    why) when numba is absent, unusable, or the pure path is asked for. Compiled once a
    process, on the first call."""
    if os.environ.get('PAM_CONTROL_ENGINE', '').lower() == 'pure':
        return None, 'the pure path (PAM_CONTROL_ENGINE=pure)'
    if 'result' in _state:
        return _state['result']
    try:
        import numba
        from numba.extending import register_jitable
    except Exception as exc:      # absent, or broken (an llvmlite that does not load)
        _state['result'] = (None, f'the pure path: numba is not importable ({exc})')
        return _state['result']
    for fn in KERNELS:
        register_jitable(fn)
    path = cache_dir()
    cached = _writable(path)
    old = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', numba.NumbaWarning)
            entry = (numba.njit(cache=cached)(sweep.run_linear),
                     numba.njit(cache=cached)(sweep.run_physical))
    finally:
        numba.config.CACHE_DIR = old
    where = f'cached in {path}' if cached else f'not cached: {path} is not writable'
    _state['result'] = (entry, f'compiled (numba {numba.__version__}, {where})')
    return _state['result']


def excursion_scan() -> Callable[..., Any] | None:
    """The compiled :func:`pam_control.core.control.limits.first_excursion` (None where the
    loop is not compiled: :func:`runners`), for a run the compiled path takes."""
    if runners()[0] is None:
        return None
    if 'scan' not in _state:
        import numba
        old = numba.config.CACHE_DIR
        path = cache_dir()
        numba.config.CACHE_DIR = str(path)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', numba.NumbaWarning)
                _state['scan'] = numba.njit(cache=_writable(path))(_first_excursion)
        finally:
            numba.config.CACHE_DIR = old
    return _state['scan']


def _first_excursion(lim: Any, kind: int, q: Any, comps: Any, n: int, dt: float) -> int:
    return limits.first_excursion(lim, kind, q, comps, n, dt)
