"""What the commands share: scenario loading with profiles and overrides, outputs, progress."""
from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from ...core.sim import parameters as P
from ...core.sim.parameters import ConfigError, parse_override
from ...core.sim.scenario import hardware_config_path, load_scenario
from ..logfiles import load_run  # noqa: F401  (the commands' one way to open a log)


def overrides(pairs) -> dict:
    return dict(parse_override(p) for p in pairs or [])


def scenario_from_args(args, extra=None):
    """Load the scenario of a command's SCENARIO, --profile and --set arguments (+ extra)."""
    values = overrides(getattr(args, 'set', None))
    if extra:
        values.update(extra)
    return load_scenario(args.scenario, values, profile=getattr(args, 'profile', None))


def add_scenario_arguments(parser, profile=True):
    parser.add_argument('scenario', metavar='SCENARIO',
                        help='scenario name (see `fwfr-takeoff scenarios`) or a YAML file')
    if profile:
        parser.add_argument('--profile', metavar='NAME[,NAME...]',
                            help='lay a robot profile over the scenario, e.g. prototype, or '
                                 'several in order, e.g. prototype,knee200 (see '
                                 '`fwfr-takeoff profiles`); names or YAML files')
    parser.add_argument('--set', action='append', metavar='KEY=VALUE',
                        help='override a parameter, e.g. --set observer.omega=100 (repeatable)')


def check_output(path) -> Path:
    """Check that a file's folder exists and that it can be written (ConfigError if not)."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise ConfigError(f'output folder {parent} does not exist')
    try:
        with open(path, 'ab'):
            pass
    except OSError as exc:
        raise ConfigError(f'cannot write {path}: {exc.strerror}') from None
    return path


def output_folder(path) -> Path:
    """Create (if needed) a writable output folder (ConfigError otherwise)."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / '.write-test'
        probe.write_text('')
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f'output folder {folder} cannot be written: {exc.strerror}') from None
    return folder


class Progress:
    """A progress line on stderr: redrawn on a terminal, every 10 % otherwise."""

    def __init__(self, label: str, stream=sys.stderr):
        self.label, self.stream, self.started = label, stream, time.monotonic()
        self.last_tenth = -1

    def __call__(self, done: int, total: int) -> None:
        fraction = done / total if total else 1.0
        bar = '#' * int(30 * fraction)
        text = (f'  {self.label} [{bar:<30}] {100 * fraction:5.1f}%  {done}/{total}  '
                f'{time.monotonic() - self.started:6.1f} s')
        if self.stream.isatty():
            self.stream.write('\r' + text + ('\n' if done >= total else ''))
        elif int(10 * fraction) != self.last_tenth:
            self.last_tenth = int(10 * fraction)
            self.stream.write(text + '\n')
        self.stream.flush()


def bridge_config_with(name: str, changes: dict, path: Path) -> Path:
    """Write the bridge's parameter file `name` (config/hardware/) with `changes` to path."""
    import yaml
    from ..launch import nest
    values = dict(P.read_parameter_file(hardware_config_path(name)), **changes)
    path.write_text(yaml.safe_dump({'/plant': {'ros__parameters': nest(values)}}))
    return path


def check_folder_of(path) -> Path:
    """Check that a file to come can be written in its folder (ConfigError if not); no file yet."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise ConfigError(f'output folder {parent} does not exist')
    if not os.access(parent, os.W_OK):
        raise ConfigError(f'cannot write in {parent}')
    return path


def write_whole(path: Path, text: str) -> None:
    """Write text to path through a temporary file beside it: never a file written half."""
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.')
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(text)
        mask = os.umask(0)   # the permissions an ordinary open() gives (mkstemp's are 0600)
        os.umask(mask)
        os.chmod(temporary, 0o666 & ~mask)
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise
