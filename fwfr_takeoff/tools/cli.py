"""
`fwfr-takeoff`: the command-line front end for whole jobs (parsing and dispatch only).

Each command lives in `tools/commands/` and returns its exit code: 0 success; 1 the job ran
but its outcome failed (the robot fell, a node failed, an unstable loop). A user mistake
(unknown scenario or profile, bad parameter, unreadable log) is one line on stderr and
exit 2, never a traceback.
"""
from __future__ import annotations

import argparse
import os
import sys

from ..core.bridge.bringup import BringupError
from ..core.ident.identification import IdentificationError
from ..core.logs.mcap_log import LogError
from ..core.sim.parameters import ConfigError
from .commands import (analysis, bench, bringup, description, graph, hardware, identify, logs,
                       pil, simulation, tune)
from .engine import EngineError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='fwfr-takeoff',
        description='Balance a flapping-wing robot on a branch before take-off: simulate, '
                    'analyse and compare the leg controllers, run the ROS graph, study logs.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for module in (simulation, analysis, tune, graph, hardware, pil, bringup, logs, identify,
                   bench, description):
        module.register(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, LogError, IdentificationError, BringupError, EngineError) as exc:
        print(f'fwfr-takeoff: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('fwfr-takeoff: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:   # output piped into `head` and the like
        sys.stdout = open(os.devnull, 'w')
        return 0


if __name__ == '__main__':
    sys.exit(main())
