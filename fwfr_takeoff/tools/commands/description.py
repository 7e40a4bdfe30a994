"""`urdf`: the robot description of a scenario's chain, as ROS tools and Foxglove read it."""
from __future__ import annotations

import sys

from .common import add_scenario_arguments, check_folder_of, scenario_from_args, write_whole


def cmd_urdf(args) -> int:
    scenario = scenario_from_args(args)
    text = scenario.urdf(plant=args.plant)
    if args.output in (None, '-'):
        sys.stdout.write(text)
        return 0
    path = check_folder_of(args.output)
    write_whole(path, text)
    what = 'the simulated plant' if args.plant else 'the controllers\' model'
    print(f'urdf: {scenario.model.n} links of {scenario.name} ({what}) in {path}')
    return 0


def register(sub) -> None:
    text = ('write the URDF of a scenario\'s chain (lengths, masses, centres of mass, '
            'inertias of its model, with a profile or an identified model file laid over '
            'it; the joints named as on /joint_states)')
    p = sub.add_parser('urdf', help=text, description=text)
    add_scenario_arguments(p)
    p.add_argument('--plant', action='store_true',
                   help='the simulated plant\'s chain (plant.*) instead of the controllers\' '
                        'model (model.*)')
    p.add_argument('-o', '--output', metavar='FILE.urdf', help='the file (default: stdout)')
    p.set_defaults(func=cmd_urdf)
