"""
The compiled kernels of a sample: built ahead of time where they were, else numba's JIT.

The kernels are written once, as numba functions: dynamics/compiled.py (the integrator,
the forward and the collocated inverse dynamics), control/compiled.py (the reference, the
observers, the cascade after the balancer, the LQG, the ADRC's prediction) and
sim/compiled.py (the sensors, the hip's clearance). `scripts/bootstrap.sh` compiles them
ahead of time (`python -m fwfr_takeoff.tools.build_kernels`) into the extension module
`_aot` beside this file, which imports in about a millisecond and without numba. Loading them
through numba instead costs about a second of CPU in every process that runs them
(numba's import, which imports scipy, and the set-up of its compiler before the first
call, even from its cache): on a 2-core machine, with the plant and the controller
starting together, that was a third of the graph's start-up.

Without `_aot` (no C compiler where it was installed, a tree built otherwise), or when
the kernels' source changed after it was built (a hash of that source is built into it),
the same functions run through numba's JIT and its on-disk cache; a stale `_aot` says so
once on stderr. Both give the same results bit for bit (tested).
"""
from __future__ import annotations

import functools
import hashlib
import importlib.util
import sys
from types import SimpleNamespace

import numpy as np

# where each kernel lives (its numba source) and its ahead-of-time signature: C-contiguous
# float64 arrays (what `kernel_array` makes) and scalars
_A1, _A2, _A3 = 'f8[::1]', 'f8[:,::1]', 'f8[:,:,::1]'
_CHAIN = f'{_A3},{_A3},{_A2},{_A2}'   # ChainModel.kernel_coefficients
DYNAMICS, CONTROL = 'fwfr_takeoff.core.dynamics.compiled', 'fwfr_takeoff.core.control.compiled'
SIM = 'fwfr_takeoff.core.sim.compiled'
SIGNATURES = {
    'rk4': (DYNAMICS, f'i8({_A2},{_A2},{_A2},f8,i8,{_CHAIN},{_A3},{_A2},{_A2})'),
    'accelerations': (DYNAMICS, f'i8({_A2},{_A2},{_A2},{_CHAIN},{_A3},{_A2})'),
    'bezier_derivatives': (CONTROL, f'void({_A3},{_A1},f8,f8,f8,{_A2})'),
    'tracking_sample': (CONTROL, f'void({_A2},{_A2},{_A1},{_A2},{_A1},b1,{_A2},f8,{_A1},'
                                 f'{_CHAIN},{_A2},{_A2})'),
    'adrc_law': (CONTROL, f'void({_A2},{_A1},{_A1},f8,f8,{_A1})'),
    'affine_map': (CONTROL, f'void({_A2},{_A1},{_A1},{_A1})'),
    'gpi_update': (CONTROL, f'void({_A2},{_A2},{_A1},{_A1},{_A1},f8,b1,{_A2},{_A1},{_A1})'),
    'measured_angles': (SIM, f'void({_A2},{_A2},f8,{_A1},{_A2})'),
    'filtered_rates': (SIM, f'void({_A2},{_A2},{_A2},f8,f8)'),
    'actuate': (SIM, f'void({_A2},{_A3},i8,{_A1},b1,{_A1},i8[::1],f8,f8,{_A1},b1[::1],{_A2},'
                     f'{_A2})'),
    'lqg_sample': (CONTROL, f'void({_A2},{_A2},{_A1},{_A1},f8,{_A2},i8,{_A2},{_A2},{_A2},'
                            f'{_A1},{_A2},{_A1},{_A1},b1,{_A1},f8,f8,f8,f8,{_A1})'),
    'momentum_measure': (CONTROL, f'void({_A2},{_A1},{_A1},{_A1},{_A1},{_A1},{_A1})'),
    'momentum_update': (CONTROL, f'void({_A2},{_A2},{_A1},{_A1},{_A2},{_A1},b1,i8,{_A2},'
                                 f'{_A2},{_A2},f8,f8,{_A1},{_A2})'),
    'momentum_prediction': (CONTROL, f'void({_A2},{_A2},{_A2},i8,f8,{_A2},{_A2},f8,f8,{_A1},'
                                     f'{_A2})'),
}
AOT_MODULE = 'fwfr_takeoff.core._aot'


def kernel_array(values) -> np.ndarray:
    """
    Return values as a writable C-contiguous float array (a copy only where needed).

    What every compiled kernel takes: numba compiles another version for each other
    layout (seconds, at the first call of a run).
    """
    array = np.ascontiguousarray(values, dtype=float)
    return array if array.flags.writeable else array.copy()


def source_hash() -> int:
    """Return a 62-bit hash of the kernels' source files (built into `_aot`)."""
    digest = hashlib.sha256()
    for module in sorted({module for module, _ in SIGNATURES.values()}):
        spec = importlib.util.find_spec(module)
        assert spec is not None and spec.origin is not None, module   # part of this package
        with open(spec.origin, 'rb') as source:
            digest.update(source.read())
    return int(digest.hexdigest()[:15], 16)


def _jit() -> SimpleNamespace:
    """Load the kernels through numba's JIT (compiled, or read from its cache) now."""
    modules = {module: importlib.import_module(module)
               for module in {module for module, _ in SIGNATURES.values()}}
    for module in modules.values():
        module.warm()
    return SimpleNamespace(**{name: getattr(modules[module], name)
                              for name, (module, _) in SIGNATURES.items()})


def ahead_of_time(warn_if_stale: bool = False):
    """Return the ahead-of-time module if it is built and current, else None."""
    try:
        aot = importlib.import_module(AOT_MODULE)
    except ImportError:
        return None
    if aot.source_hash() == source_hash():
        return aot
    if warn_if_stale:
        print('fwfr_takeoff: the ahead-of-time kernels are older than their source: numba '
              'compiles them instead (rebuild: python -m fwfr_takeoff.tools.build_kernels)',
              file=sys.stderr)
    return None


@functools.lru_cache(maxsize=None)
def kernels():
    """Return the kernels, loaded: the ahead-of-time module if current, else numba's JIT."""
    return ahead_of_time(warn_if_stale=True) or _jit()
