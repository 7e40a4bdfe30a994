"""
`python -m fwfr_takeoff.tools.build_kernels`: compile the kernels ahead of time.

numba's ahead-of-time compiler (numba.pycc) turns the kernels of core/kernels.py's table
into the extension module fwfr_takeoff/core/_aot (about 10 s; a C compiler is needed),
with the hash of their source built in so that a stale module is never used. numba marks
pycc as pending deprecation: where it is gone, or no C compiler is found, this exits 1
with the reason and the kernels run through numba's JIT (core/kernels.py).
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time
import warnings
from pathlib import Path

from ..core import kernels as K


def build(output_dir: Path) -> Path:
    """Compile every kernel of `kernels.SIGNATURES` into output_dir; return the module's path."""
    with warnings.catch_warnings():   # pycc's own pending-deprecation warning
        warnings.simplefilter('ignore')
        from numba.core import compiler
        from numba.pycc import CC, compiler as pycc_compiler

    class NumpyErrors(compiler.Flags):
        """
        Keep the kernels' floating point rules in the exported functions too.

        njit's error_model='numpy' gives inf or NaN, never ZeroDivisionError; pycc builds
        the exported functions with Python's rules unless told.
        """

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.error_model = 'numpy'

    pycc_compiler.Flags = NumpyErrors
    name = K.AOT_MODULE.rsplit('.', 1)[1]
    cc = CC(name)
    cc.output_dir = str(output_dir)
    cc.verbose = False
    for kernel, (module, signature) in K.SIGNATURES.items():
        cc.export(kernel, signature)(getattr(importlib.import_module(module), kernel).py_func)
    digest = K.source_hash()
    namespace: dict = {}
    exec(f'def source_hash():\n    return {digest}\n', namespace)   # a constant of the module
    cc.export('source_hash', 'i8()')(namespace['source_hash'])
    cc.compile()
    return next(output_dir.glob(f'{name}.*'))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m fwfr_takeoff.tools.build_kernels',
        description='compile the per-sample kernels ahead of time (numba.pycc) into '
                    'fwfr_takeoff/core/_aot, so that the nodes and the simulator load them '
                    'in a millisecond without numba')
    parser.add_argument('--force', action='store_true',
                        help='build even if the module is current (its hash matches)')
    args = parser.parse_args(argv)
    if not args.force and K.ahead_of_time() is not None:
        print('build_kernels: the ahead-of-time kernels are current')
        return 0
    started = time.monotonic()
    try:
        path = build(Path(K.__file__).parent)
    except Exception as exc:   # any failure leaves the JIT in charge, which always works
        print(f'build_kernels: not built ({type(exc).__name__}: {exc}); the kernels run '
              'through numba\'s JIT instead', file=sys.stderr)
        return 1
    print(f'build_kernels: {path} ({time.monotonic() - started:.1f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
