"""The per-sample kernels: built ahead of time here, equal to numba's JIT bit for bit."""
import importlib
import re
import subprocess
import sys

import numpy as np
import pytest
from numba import njit

from fwfr_takeoff.core import kernels as K
from fwfr_takeoff.core.control import compiled as control_jit
from fwfr_takeoff.core.dynamics import compiled as dynamics_jit
from fwfr_takeoff.core.dynamics.model import ChainModel
from fwfr_takeoff.core.sim import compiled as sim_jit

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def aot():
    module = K.ahead_of_time()
    assert module is not None, ('the ahead-of-time kernels are not built or stale: '
                                'scripts/bootstrap.sh builds them')
    return module


def _arguments(rng):
    """Arguments of every kernel on a rigid 4-link chain, each call's outputs fresh."""
    chain = ChainModel(masses=[0.15, 0.03, 0.02, 0.01], lengths=[0.08, 0.12, 0.15, 0.1],
                       gravity=9.81, com_along=[0.05, 0.07, 0.1, 0.05],
                       com_across=[0.0, 0.01, -0.01, 0.0], inertia=[1e-5, 2e-5, 3e-5, 1e-5])
    coefficients = chain.kernel_coefficients
    friction = ChainModel(chain.masses, chain.lengths, torque_gain=[1.1, 0.9, 1.0],
                          viscous_friction=[1e-3, 2e-4, 0.0],
                          coulomb_friction=[2e-3, 1e-3, 5e-4]).joint_friction
    runs, n = 3, chain.n
    q, dq = rng.uniform(-np.pi, np.pi, (runs, n)), rng.normal(size=(runs, n))
    torque = rng.normal(size=(runs, n - 1)) * 0.05
    return {
        'rk4': lambda: (q, dq, torque, 0.002, 2, *coefficients, friction, np.empty((runs, n)),
                        np.empty((runs, n))),
        'accelerations': lambda: (q, dq, torque, *coefficients, friction,
                                  np.empty((runs, n))),
        'bezier_derivatives': lambda: (rng.normal(size=(5, 2, 8)), np.arange(1.0, 9.0), 0.5,
                                       2.0, 1.3, np.empty((5, 2))),
        'tracking_sample': lambda: (q, dq, torque[:, 0] * 10, rng.normal(size=(3, n - 2)),
                                    np.array([45.0, 675.0, 3375.0]), True,
                                    rng.normal(size=(runs, n - 2)), 0.002,
                                    np.array([0.1, 0.2, 0.2]), *coefficients,
                                    np.empty((runs, n - 1)), np.empty((runs, n - 1))),
        'gpi_update': lambda: (rng.normal(size=(runs, 5)), q, rng.normal(size=n),
                               rng.normal(size=n), rng.normal(size=runs), 0.1,
                               bool(rng.integers(2)), rng.normal(size=(5, 5)),
                               rng.normal(size=5), rng.normal(size=5)),
        'adrc_law': lambda: (rng.normal(size=(runs, 5)), rng.normal(size=5),
                             rng.normal(size=4), 0.02, 0.1, np.empty(runs)),
        'momentum_measure': lambda: (q, rng.normal(size=n), rng.normal(size=n),
                                     rng.normal(size=n), rng.normal(size=n), np.empty(runs),
                                     np.empty(runs)),
        'momentum_update': lambda: (rng.normal(size=(runs, 6)), rng.normal(size=(runs, n - 2)),
                                    rng.normal(size=runs), rng.normal(size=runs),
                                    rng.normal(size=(runs, n - 2)), rng.normal(size=runs),
                                    bool(rng.integers(2)), int(rng.integers(1, 4)),
                                    rng.normal(size=(6, 6)),
                                    rng.normal(size=(6, n - 1)), rng.normal(size=(6, 2)), 0.3,
                                    -0.2, rng.normal(size=n - 2), np.empty((runs, 5))),
        'momentum_prediction': lambda: (rng.normal(size=(runs, 5)),
                                        rng.normal(size=(runs, n - 2)),
                                        rng.normal(size=(runs, 2)), int(rng.integers(2)), 0.05,
                                        rng.normal(size=(5, 5)), rng.normal(size=(5, n - 1)),
                                        0.3, -0.2, rng.normal(size=n - 2), np.empty((runs, 5))),
        'affine_map': lambda: (rng.normal(size=(12, 10)), rng.normal(size=10),
                               rng.normal(size=10), np.empty(12)),
        'measured_angles': lambda: (q, rng.normal(size=(runs, n)), 0.01,
                                    np.array([0.0, 1e-3, 2e-3, 0.0]), np.empty((runs, n))),
        'filtered_rates': lambda: (q, q + rng.normal(size=(runs, n)) * 1e-3,
                                   rng.normal(size=(runs, n)), 0.6, 0.002),
        'actuate': lambda: (np.where(rng.uniform(size=(6, 2)) < 0.1, np.nan,
                                     rng.normal(size=(6, 2)) * 0.2),
                            rng.normal(size=(2, 6, 2)) * 0.2, int(rng.integers(2)),
                            np.array([0.1, 0.2]), bool(rng.integers(2)), rng.normal(size=6),
                            rng.integers(0, 3, 6), 0.01, 0.003,
                            np.array([np.nan, 0.0, 0.01, -0.01, 0.004, np.nan]),
                            rng.uniform(size=6) < 0.3, rng.normal(size=(6, 2)) * 0.1,
                            np.empty((6, 2))),
        'lqg_sample': lambda: (rng.normal(size=(runs, 4)), q, rng.normal(size=2),
                               rng.normal(size=runs), 0.1, rng.normal(size=(runs, 2)), 1,
                               rng.normal(size=(1, 4)), rng.normal(size=(2, 4)),
                               rng.normal(size=(4, 4)) * 0.3, rng.normal(size=4),
                               rng.normal(size=(4, 2)), rng.normal(size=4),
                               rng.normal(size=4), True, rng.normal(size=runs), 0.3, 0.002,
                               0.01, 0.05, np.empty(runs)),
    }


@pytest.mark.parametrize('name', sorted(K.SIGNATURES))
def test_ahead_of_time_equals_the_jit_bit_for_bit(aot, name):
    jit = {**vars(dynamics_jit), **vars(control_jit), **vars(sim_jit)}[name]
    make = _arguments(np.random.default_rng(4))[name]
    for _ in range(5):
        arguments = make()
        copies = [np.copy(a) if isinstance(a, np.ndarray) else a for a in arguments]
        assert getattr(aot, name)(*arguments) == jit(*copies)
        for mine, theirs in zip(arguments, copies):   # outputs and arrays updated in place
            if isinstance(mine, np.ndarray):
                assert np.array_equal(mine, theirs, equal_nan=True)


# an LLVM float instruction or call with a fast-math flag (any of them lets LLVM reorder,
# contract or approximate), and an x86 fused multiply-add in the machine code
FAST_MATH = re.compile(r'\b(fadd|fsub|fmul|fdiv|frem|fneg|fcmp|call)\s+'
                       r'(fast|contract|reassoc|afn|arcp|nnan|ninf|nsz)\b')
FUSED = re.compile(r'\bv?fn?m(add|sub)\d')


@pytest.mark.parametrize('name', sorted(K.SIGNATURES))
def test_the_jit_for_this_cpu_computes_what_the_generic_module_does(name):
    """
    Why ahead of time = JIT holds on any x86-64 machine (ARCHITECTURE.md, Floating point).

    The module is compiled for a generic x86-64 (SSE2 scalar doubles), the JIT for this CPU
    (AVX2, FMA...). They agree bit for bit because the kernels' operations are plain
    IEEE-754 ones that no CPU may change: no fast-math flag in the IR and no fused
    multiply-add in this CPU's code (a fused a·b + c rounds once, not twice); both call the
    process's libm for sin, cos and sqrt.
    """
    module, signature = K.SIGNATURES[name]
    kernel = njit(signature, error_model='numpy')(
        getattr(importlib.import_module(module), name).py_func)   # fresh: not from a cache
    assert not FAST_MATH.search(kernel.inspect_llvm(kernel.signatures[0]))
    assert not FUSED.search(kernel.inspect_asm(kernel.signatures[0]))


def test_the_checks_of_plain_floating_point_would_see_fast_math():
    kernel = njit('void(f8[::1],f8[::1],f8[::1])', fastmath=True)(_multiply_add)
    assert FAST_MATH.search(kernel.inspect_llvm(kernel.signatures[0]))
    assert FUSED.search(kernel.inspect_asm(kernel.signatures[0])) or \
        'fma' not in open('/proc/cpuinfo').read()   # a CPU without FMA fuses nothing


def _multiply_add(a, b, out):
    for i in range(a.shape[0]):
        out[i] = a[i] * b[i] + out[i]


def test_ahead_of_time_keeps_numpy_floating_point_rules(aot):
    """0/0 gives NaN, as in the JIT's error_model='numpy', not ZeroDivisionError."""
    out, expected = np.empty((5, 1)), np.empty((5, 1))
    aot.bezier_derivatives(np.ones((5, 1, 8)), np.ones(8), 0.0, 0.0, 0.0, out)
    control_jit.bezier_derivatives(np.ones((5, 1, 8)), np.ones(8), 0.0, 0.0, 0.0, expected)
    assert np.isnan(out[0, 0]) and np.array_equal(out, expected, equal_nan=True)


def test_a_stale_module_is_never_used(aot, monkeypatch, capsys):
    monkeypatch.setattr(K, 'source_hash', lambda: aot.source_hash() + 1)
    assert K.ahead_of_time(warn_if_stale=True) is None
    assert 'older than their source' in capsys.readouterr().err
    assert K.kernels.__wrapped__().rk4 is dynamics_jit.rk4


def test_the_nodes_and_the_simulator_run_without_numba(aot):
    """With the module built, a simulation never imports numba (a second of start-up)."""
    script = ('import sys\nfrom fwfr_takeoff.core.sim.scenario import load_scenario\n'
              'from fwfr_takeoff.core.sim.simulator import simulate\n'
              "simulate(load_scenario('paper_sim', {'timing.duration': 0.1}, "
              "profile='prototype'))\nprint('numba' in sys.modules)")
    out = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'False'
