"""
The firmware's C sources (firmware/), built with the host's C compiler.

`build_library` gives the shared library the Nucleo emulator loads through ctypes, so the
code the emulator runs is the code meant for the Nucleo; `build_host_tests` the host test
program of firmware/test. Builds go to a cache folder keyed by the sources' hash.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

PACKAGE = 'fwfr_takeoff'
CFLAGS = ['-std=c99', '-O2', '-Wall', '-Wextra', '-Werror', '-pedantic', '-Wconversion']


def firmware_dir() -> Path:
    """Return the firmware folder of the source tree, or of the installed share folder."""
    candidates = [Path(__file__).resolve().parents[2] / 'firmware']
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]:
        if prefix:
            candidates.append(Path(prefix) / 'share' / PACKAGE / 'firmware')
    for candidate in candidates:
        if (candidate / 'src' / 'fwfr_firmware.c').is_file():
            return candidate
    raise FileNotFoundError('the firmware sources (firmware/src) are not installed')


FIRMWARE = firmware_dir()
VECTORS = FIRMWARE / 'test' / 'vectors.txt'


class FirmwareBuildError(RuntimeError):
    """No C compiler, or the firmware did not compile (the message holds its output)."""


def compiler() -> str:
    for name in (os.environ.get('CC', ''), 'cc', 'gcc', 'clang'):
        if name and shutil.which(name):
            return name
    raise FirmwareBuildError('no C compiler (cc, gcc or clang) on PATH; set CC')


def _build(kind: str, sources: list, extra: list, cache: Path | None) -> Path:
    inputs = sorted(FIRMWARE.glob('src/*.c')) + sorted(FIRMWARE.glob('include/*.h')) + sources
    digest = hashlib.sha256(b''.join(p.read_bytes() for p in inputs)).hexdigest()[:16]
    folder = cache or Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache')) / PACKAGE
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f'{kind}-{digest}'
    if target.is_file():
        return target
    partial = target.with_name(target.name + f'.{os.getpid()}.tmp')
    command = [compiler(), *CFLAGS, '-I', str(FIRMWARE / 'include'), *extra,
               *map(str, sorted(FIRMWARE.glob('src/*.c'))), *map(str, sources), '-o',
               str(partial)]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise FirmwareBuildError(f'{" ".join(command)}\n{result.stdout}{result.stderr}')
    partial.replace(target)   # atomic: parallel builds never see half a file
    return target


def build_library(cache: Path | None = None) -> Path:
    """Build (once) and return the firmware core as a shared library."""
    return _build('libfwfr_firmware.so', [], ['-shared', '-fPIC'], cache)


def build_host_tests(cache: Path | None = None):
    """Return run(vectors_path, fuzz_frames) -> CompletedProcess of firmware/test."""
    program = _build('test_firmware', [FIRMWARE / 'test' / 'test_firmware.c'], [], cache)

    def run(vectors: Path, fuzz_frames: int) -> subprocess.CompletedProcess:
        return subprocess.run([str(program), str(vectors), str(fuzz_frames)],
                              capture_output=True, text=True, timeout=300)
    return run
