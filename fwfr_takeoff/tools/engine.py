"""
The engine of the studies: their chunks of draws as tasks of a Dask client.

`montecarlo`, `identify-study` and `tune` hand their work to a `StudyEngine` as chunks
(a key and the arguments of a module-level function). By default the engine starts a
local cluster of `jobs` worker processes (one thread each: the simulator is numpy and
compiled kernels, which hold the GIL between calls); with `scheduler` it joins a Dask
scheduler the user started (`dask scheduler`, then `dask worker ADDRESS` on each machine,
or dask-ssh / dask-jobqueue), whose workers must have this package installed with its
compiled kernels (`pip install .` then `python -m fwfr_takeoff.tools.build_kernels`, or
the repository's `scripts/bootstrap.sh`).

A chunk's result does not depend on which worker ran it nor on the other chunks (each
rebuilds its study from the study's seed; core/sim/montecarlo.py), so a study's numbers
are the same, bit for bit, for any number of workers and any chunking. With `resume` each
chunk's result is written to that folder as it arrives (JSON: floats round-trip exactly)
and a chunk already there is not run again: an interrupted study goes on from the chunks
it has. A worker that dies mid-chunk has its chunk run again on another (Dask's
`distributed.scheduler.allowed-failures`, 3); a chunk that kills workers every time, or a
cluster left without workers, stops the study with its finished chunks kept. Workers
without the package are named, one line each, and left without work.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Callable, Optional


class EngineError(RuntimeError):
    """The study cannot go on (no scheduler, no worker with the package, a chunk that kills)."""


# a chunk should take 0.1-1 s (Dask's task size guidance: its per-task overhead is about
# 1 ms, and a task much longer balances badly over workers): the studies size theirs by
# this many simulated sample-runs (one 2 ms sample of one run of the 3-link chain), about
# 0.45 s on this project's 2-core machine (a batch of 24 paper_sim runs of 2501 samples
# with the prototype profile: 19 ms a run)
CHUNK_SAMPLE_RUNS = 60_000

SCHEDULER_TIMEOUT_S = 10
NO_WORKER_S = 60   # s: a cluster without a worker this long stops the study


def chunk_bounds(total: int, per_chunk: int) -> list:
    """Split range(total) into consecutive (first, last) of at most per_chunk each."""
    per_chunk = max(1, int(per_chunk))
    return [(a, min(a + per_chunk, total)) for a in range(0, total, per_chunk)]


def runs_per_chunk(samples_per_run: int) -> int:
    """How many runs of `samples_per_run` samples make a chunk of CHUNK_SAMPLE_RUNS."""
    return max(1, CHUNK_SAMPLE_RUNS // max(1, samples_per_run))


def _package_on_worker() -> str:
    """Run on a worker: the version of fwfr_takeoff it imports (ImportError if none)."""
    from fwfr_takeoff.core import kernels
    kernels.kernels()   # the compiled kernels load, or this worker cannot simulate
    import importlib.metadata
    try:
        return importlib.metadata.version('fwfr_takeoff')
    except importlib.metadata.PackageNotFoundError:   # a source tree on its path
        return 'source'


class StudyEngine:
    """
    A Dask client for a study's chunks; use as a context manager.

    jobs: worker processes of the local cluster (None: the machine's cores); scheduler: the
    address of a running Dask scheduler instead (tcp://host:8786); resume: a folder for
    the chunks' results (created; its chunks of this study are taken, not run again);
    study: what identifies the study (its command's arguments), so that a folder holding
    another study's chunks is refused; log: where the engine's one-line notes go.
    """

    def __init__(self, jobs: Optional[int] = None, scheduler: Optional[str] = None,
                 resume: Optional[Path] = None, study: Optional[dict] = None,
                 log=sys.stderr):
        if jobs is not None and jobs < 1:
            raise EngineError(f'--jobs must be >= 1, got {jobs}')
        self.jobs = jobs or os.cpu_count() or 1
        self.scheduler = scheduler
        self.resume = Path(resume) if resume else None
        self.study = study or {}
        self.log = log
        self.client = None
        self.cluster = None
        self.workers: list = []   # the addresses of the workers with the package
        self.restricted = False   # some workers lack it: the chunks go to the others only

    # --- the cluster -------------------------------------------------------------------
    def __enter__(self) -> 'StudyEngine':
        from distributed import Client, LocalCluster
        if self.resume is not None:
            self._open_resume_folder()
        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout=SCHEDULER_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:
                raise EngineError(f'the Dask scheduler at {self.scheduler} does not answer '
                                  f'within {SCHEDULER_TIMEOUT_S} s ({exc})') from None
        else:
            # the cluster's own logging (worker starts, a nanny restarting a dead worker)
            # goes to stderr at WARNING; this engine says what matters in one line
            # on loopback, its HTTP server on a free port (two studies at once do not
            # contend for Dask's 8787)
            self.cluster = LocalCluster(n_workers=self.jobs, threads_per_worker=1,
                                        processes=True, host='127.0.0.1',
                                        dashboard_address='127.0.0.1:0',
                                        silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        self._check_workers()
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def _check_workers(self) -> None:
        if not self.scheduler:
            self.client.wait_for_workers(self.jobs, timeout=120)
        elif not self.client.scheduler_info().get('workers'):
            raise EngineError(f'the Dask scheduler at {self.scheduler} has no workers: start '
                              f'some with `dask worker {self.scheduler}`')
        found = self.client.run(_package_on_worker, on_error='return')
        for address, version in sorted(found.items()):
            if isinstance(version, BaseException):
                print(f'engine: worker {address} cannot run a study ({type(version).__name__}: '
                      f'{version}); it gets no chunk', file=self.log, flush=True)
            else:
                self.workers.append(address)
        self.restricted = len(self.workers) < len(found)
        if not self.workers:
            raise EngineError('no Dask worker can run a study: install fwfr_takeoff with its '
                              'compiled kernels where the workers run (docs, Studies on a '
                              'cluster)')

    # --- the chunks -----------------------------------------------------------------------
    def _open_resume_folder(self) -> None:
        self.resume.mkdir(parents=True, exist_ok=True)
        spec = self.resume / 'study.json'
        if spec.exists():
            held = json.loads(spec.read_text())
            if held != json.loads(json.dumps(self.study)):
                raise EngineError(f'{self.resume} holds the chunks of another study '
                                  f'({held}); give another folder or the same arguments')
        else:
            spec.write_text(json.dumps(self.study, indent=1))

    def _chunk_path(self, key: str) -> Path:
        digest = hashlib.sha1(key.encode()).hexdigest()[:16]
        return self.resume / f'chunk-{digest}.json'

    def map(self, func: Callable, chunks: list, progress=None) -> list:
        """
        Run func(*args) for each (key, args) of `chunks`; return the results in their order.

        progress(done, total) is called as chunks finish (those taken from the resume
        folder count as done at once). A chunk whose task raises an error of the study
        (a bad parameter) raises it here; a chunk that killed its workers, or a cluster
        without a worker for NO_WORKER_S, raises EngineError naming it, the finished
        chunks kept.
        """
        from distributed import wait
        from distributed.scheduler import KilledWorker
        results: dict = {}
        if self.resume is not None:
            for key, _ in chunks:
                path = self._chunk_path(key)
                if path.exists():
                    results[key] = json.loads(path.read_text())['result']
        total = len(chunks)
        if progress:
            progress(len(results), total)
        # restricted to the workers with the package only where some lack it: a local
        # cluster's nanny restarts a dead worker under another address
        where = dict(workers=self.workers, allow_other_workers=False) if self.restricted else {}
        futures = {self.client.submit(func, *args, pure=False, **where): key
                   for key, args in chunks if key not in results}
        pending, without_workers = set(futures), None
        try:
            while pending:
                try:
                    done, pending = wait(pending, timeout=2.0, return_when='FIRST_COMPLETED')
                except TimeoutError:
                    done = set()
                for future in done:
                    key = futures[future]
                    try:
                        results[key] = future.result()
                    except KilledWorker as exc:
                        raise EngineError(self._stopped(
                            f'chunk {key} killed every worker that ran it ({exc})',
                            results)) from None
                    if self.resume is not None:
                        self._keep(key, results[key])
                    if progress:
                        progress(len(results), total)
                if done or self.client.scheduler_info().get('workers'):
                    without_workers = None
                elif without_workers is None:
                    without_workers = time.monotonic()
                elif time.monotonic() - without_workers > NO_WORKER_S:
                    raise EngineError(self._stopped(
                        f'the cluster has had no worker for {NO_WORKER_S} s', results))
        finally:
            for future in pending:
                future.cancel()
        return [results[key] for key, _ in chunks]

    def _keep(self, key: str, result) -> None:
        path = self._chunk_path(key)
        partial = path.with_suffix('.part')
        partial.write_text(json.dumps({'key': key, 'result': result}))
        partial.replace(path)   # whole or absent, even if the study is killed here

    def _stopped(self, why: str, results: dict) -> str:
        kept = (f'the {len(results)} finished chunks are kept in {self.resume}: run the same '
                f'command with --resume {self.resume} to go on' if self.resume is not None
                else f'{len(results)} chunks had finished (give --resume DIR to keep them)')
        return f'{why}; {kept}'


def add_engine_arguments(parser, jobs_help: str = 'worker processes of the local Dask '
                         'cluster (default: the machine\'s cores)') -> None:
    """Add the engine's options to a study command: --jobs, --scheduler, --resume."""
    parser.add_argument('--jobs', type=int, default=None, help=jobs_help)
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run the chunks on this Dask scheduler\'s workers instead '
                             '(tcp://host:8786; they need this package: docs, Studies on a '
                             'cluster)')
    parser.add_argument('--resume', metavar='DIR',
                        help='keep each chunk\'s result in DIR and take those already there '
                             '(an interrupted study goes on where it stopped)')


def engine_from_args(args, study: dict, log=sys.stderr) -> StudyEngine:
    return StudyEngine(args.jobs, args.scheduler, args.resume, study, log)
