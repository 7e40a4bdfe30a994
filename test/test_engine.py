"""
The study engine: chunks of draws as Dask tasks, on a local cluster or a scheduler's workers.

A study's numbers are the same whatever the workers and the chunks; an interrupted study
goes on from the chunks it kept; a scheduler that does not answer, a worker that dies and
a worker without the package each get one line and never a silent partial result.
"""
import json
import os
import socket
import subprocess
import time

import pytest

from fwfr_takeoff.core.sim import montecarlo as mc
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.tools import engine as en
from fwfr_takeoff.tools.commands.simulation import study_chunk
from graph_helpers import CLI, REPO

VARY = {'masses': 0.1, 'lengths': 0.1}
RUNS = 24


@pytest.fixture(scope='module')
def scenario():
    return load_scenario('paper_sim', {'timing.duration': 1.0}, profile='prototype')


@pytest.fixture(scope='module')
def alone(scenario):
    """Run the study in this process, all runs in one batch (no engine)."""
    return mc.run_study(mc.MonteCarloStudy(scenario, RUNS, 7, VARY))


def _chunks(scenario, per_chunk):
    """Return the study as the engine's chunks of per_chunk runs (montecarlo sizes its own)."""
    params = dict(scenario.params, **{'controller.mode': 'adrc'})
    return [(f'adrc-{a}-{b}', (params, RUNS, 7, VARY, a, b))
            for a, b in en.chunk_bounds(RUNS, per_chunk)]


def _flat(parts):
    return [m for part in parts for m in part]


def test_chunks_split_the_runs_whole_and_in_order():
    assert en.chunk_bounds(10, 4) == [(0, 4), (4, 8), (8, 10)]
    assert en.chunk_bounds(3, 10) == [(0, 3)]
    assert en.runs_per_chunk(10 ** 9) == 1


def test_one_worker_and_two_give_the_study_of_one_batch_bit_for_bit(scenario, alone):
    with en.StudyEngine(jobs=1) as one:
        by_one = _flat(one.map(study_chunk, _chunks(scenario, 5)))
    with en.StudyEngine(jobs=2) as two:
        by_two = _flat(two.map(study_chunk, _chunks(scenario, 7)))
    assert by_one == alone and by_two == alone   # floats compared exactly


def test_an_interrupted_study_resumes_from_its_chunks(scenario, alone, tmp_path):
    spec = {'study': 'test', 'runs': RUNS}
    chunks = _chunks(scenario, 6)
    with en.StudyEngine(jobs=2, resume=tmp_path, study=spec) as engine:
        assert _flat(engine.map(study_chunk, chunks)) == alone
    kept = sorted(tmp_path.glob('chunk-*.json'))
    assert len(kept) == len(chunks)
    kept[0].unlink()   # as if the study had stopped before this chunk
    seen = []
    with en.StudyEngine(jobs=1, resume=tmp_path, study=spec) as engine:
        again = _flat(engine.map(study_chunk, chunks, lambda done, total: seen.append(done)))
    assert again == alone
    assert seen[0] == len(chunks) - 1   # the kept chunks count as done at once
    with pytest.raises(en.EngineError, match='holds the chunks of another study'):
        with en.StudyEngine(jobs=1, resume=tmp_path, study=dict(spec, runs=RUNS + 1)):
            pass


def test_montecarlo_gives_the_same_numbers_with_one_and_two_workers(tmp_path):
    common = ['montecarlo', 'paper_sim', '--profile', 'prototype', '--runs', '40', '--seed',
              '3', '--vary', 'masses=10%', '--set', 'timing.duration=1.0', '--json']
    outputs = []
    for jobs in ('1', '2'):
        run = subprocess.run(CLI + common + ['--jobs', jobs], capture_output=True, text=True,
                             timeout=300)
        assert run.returncode == 0, run.stderr
        assert 'chunks [' in run.stderr   # the progress over the tasks
        outputs.append(json.loads(run.stdout))
    assert outputs[0] == outputs[1]


def test_a_scheduler_that_does_not_answer_is_one_line():
    with socket.socket() as sock:   # a port where nothing listens
        sock.bind(('127.0.0.1', 0))
        port = sock.getsockname()[1]
    run = subprocess.run(CLI + ['montecarlo', 'paper_sim', '--runs', '2', '--scheduler',
                                f'tcp://127.0.0.1:{port}'],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1].startswith(
        f'fwfr-takeoff: error: the Dask scheduler at tcp://127.0.0.1:{port} does not answer')
    assert 'Traceback' not in run.stderr


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


class Cluster:
    """A Dask scheduler and workers on 127.0.0.1, started as a user would (`dask ...`)."""

    def __init__(self, tmp_path):
        self.address = f'tcp://127.0.0.1:{_free_port()}'
        self.dask = str(REPO / '.venv' / 'bin' / 'dask')
        self.tmp_path = tmp_path
        self.procs = [subprocess.Popen(
            [self.dask, 'scheduler', '--host', '127.0.0.1', '--port',
             self.address.rsplit(':', 1)[1], '--no-dashboard'],
            stdout=subprocess.DEVNULL, stderr=open(tmp_path / 'scheduler.log', 'w'))]

    def worker(self, env=None) -> subprocess.Popen:
        proc = subprocess.Popen([self.dask, 'worker', self.address, '--nthreads', '1',
                                 '--no-nanny', '--host', '127.0.0.1', '--no-dashboard'],
                                stdout=subprocess.DEVNULL,
                                stderr=open(self.tmp_path / f'worker{len(self.procs)}.log', 'w'),
                                env=env)
        self.procs.append(proc)
        return proc

    def wait_for(self, workers: int) -> None:
        from distributed import Client
        with Client(self.address, timeout=60) as client:
            client.wait_for_workers(workers, timeout=120)

    def close(self) -> None:
        for proc in reversed(self.procs):
            proc.kill()
            proc.wait()


@pytest.fixture
def cluster(tmp_path):
    made = Cluster(tmp_path)
    yield made
    made.close()


def test_a_worker_that_dies_mid_study_leaves_the_numbers_as_they_were(cluster, scenario, alone):
    doomed = cluster.worker()
    cluster.worker()
    cluster.wait_for(2)
    killed = []

    def kill_after_first(done, total):
        if done >= 1 and not killed:
            doomed.kill()
            killed.append(time.monotonic())
    with en.StudyEngine(scheduler=cluster.address) as engine:
        assert len(engine.workers) == 2
        result = _flat(engine.map(study_chunk, _chunks(scenario, 2), kill_after_first))
    assert killed and result == alone


def test_a_worker_without_the_package_gets_no_chunk(cluster, scenario, alone, tmp_path):
    # a folder first on the worker's path whose fwfr_takeoff cannot be imported: as on a
    # machine where the package is not installed
    stub = tmp_path / 'stub' / 'fwfr_takeoff'
    stub.mkdir(parents=True)
    (stub / '__init__.py').write_text('raise ImportError("fwfr_takeoff is not installed here")\n')
    without = cluster.worker(env=dict(os.environ, PYTHONPATH=str(stub.parent)))
    cluster.worker()
    cluster.wait_for(2)
    notes = tmp_path / 'notes.txt'
    with open(notes, 'w') as log:
        with en.StudyEngine(scheduler=cluster.address, log=log) as engine:
            assert len(engine.workers) == 1
            result = _flat(engine.map(study_chunk, _chunks(scenario, 6)))
    assert result == alone
    lines = notes.read_text().splitlines()
    assert len(lines) == 1 and 'cannot run a study' in lines[0] and 'not installed' in lines[0]
    assert without.poll() is None   # named, not stopped: it is the user's
