"""
Print the environment that gives this machine the floating point of another x86-64 CPU.

The suite must pass on any machine (ARCHITECTURE.md, Floating point): no test may depend
on the last bits that numpy's and OpenBLAS's CPU dispatch produce. `scripts/test.sh` runs
the core's tests a second time in this environment, which changes those bits here:
- numpy: its vector code for every instruction set it dispatches to here is turned off
  (NPY_DISABLE_CPU_FEATURES), so it runs its baseline's, an older CPU's; only a dispatched
  target can be turned off (not the baseline numpy was built for, not one this CPU lacks);
- OpenBLAS: the SSE3 kernels every x86-64 has (OPENBLAS_CORETYPE=Prescott), not the ones
  it picks for this CPU.
Prints shell `export` lines, and a comment line saying what it chose.
"""
from __future__ import annotations

from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__


def main() -> None:
    found = [target for target in __cpu_dispatch__ if __cpu_features__.get(target)]
    if found:
        print(f'export NPY_DISABLE_CPU_FEATURES="{" ".join(found)}"')
    print('export OPENBLAS_CORETYPE=Prescott')
    print(f'# numpy without {" ".join(found) or "(nothing to turn off)"}, OpenBLAS with its '
          'SSE3 kernels')


if __name__ == '__main__':
    main()
