"""Identification: the regressor's defining property, a fit from logs, the model file, bad logs."""
import json
import subprocess

import numpy as np
import pytest

from fwfr_takeoff.core.dynamics.model import ChainModel, base_parameter_names
from fwfr_takeoff.core.dynamics.verification import JacobianChain
from fwfr_takeoff.core.ident import identification as ident
from fwfr_takeoff.core.ident import study
from fwfr_takeoff.core.logs.mcap_log import LogWriter, read_log
from fwfr_takeoff.core.logs.runlog import write_simulation
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.sim.parameters import read_parameter_file
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate
from graph_helpers import CLI

pytestmark = pytest.mark.unit

PLANT_KEYS = ('masses', 'lengths', 'com_along', 'com_across', 'inertia', 'torque_gain',
              'viscous_friction', 'coulomb_friction')
# draw 5 of the default study (seed 0, 20 draws): the nominal model lets it fall inverted
DRAW = 5


def run(*args):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True,
                          timeout=600)


def test_regressor_times_base_parameters_is_the_independent_inverse_dynamics():
    rng = np.random.default_rng(3)
    lengths = np.array([0.075, 0.125, 0.158, 0.06])
    rigid = dict(masses=[0.158, 0.025, 0.0285, 0.012], lengths=lengths,
                 com_along=lengths * rng.uniform(0.3, 0.9, 4),
                 com_across=rng.uniform(-0.01, 0.01, 4), inertia=rng.uniform(1e-6, 5e-5, 4))
    chain, other = ChainModel(**rigid), JacobianChain(**rigid)
    q, dq, ddq = rng.normal(size=(3, 12, 4))
    regressor = chain.regressor(q, dq, ddq)
    assert regressor.shape == (12, 4, 24) and len(base_parameter_names(4)) == 24
    for k in range(12):
        m, cdq, g = other.terms(q[k], dq[k])
        np.testing.assert_allclose(regressor[k] @ chain.base_parameters, m @ ddq[k] + cdq + g,
                                   rtol=0, atol=1e-14)
    # each column is the dynamics of one parameter: linear, so a sum of chains adds up
    twice = ChainModel(**{**rigid, 'masses': 2 * np.array(rigid['masses']),
                          'inertia': 2 * rigid['inertia']})
    np.testing.assert_allclose(twice.base_parameters, 2 * chain.base_parameters, rtol=1e-14)


def _plant_overrides(plants, r: int) -> dict:
    return {f'plant.{key}': np.asarray(getattr(plants, key)[r]).tolist() for key in PLANT_KEYS}


@pytest.fixture(scope='module')
def draw(tmp_path_factory):
    """Two excitation logs of one robot drawn within ±10 %, with friction, the prototype's."""
    folder = tmp_path_factory.mktemp('ident')
    nominal = load_scenario('excitation', profile='prototype').model
    plants = study.draw_plants(nominal, 20, 0.10, 0)
    truth = study.one_plant(plants, DRAW)
    overrides = _plant_overrides(plants, DRAW)
    paths = []
    for name, seed in (('fit', 11), ('check', 12)):
        scenario = load_scenario('excitation', {**overrides, 'sensors.seed': seed},
                                 profile='prototype')
        path = folder / f'{name}.mcap'
        write_simulation(path, simulate(scenario))
        paths.append(path)
    return folder, paths, truth, overrides


def test_identify_finds_the_plant_and_writes_a_model_that_balances_it(draw):
    folder, (fit, check), plant, overrides = draw
    model = folder / 'model.yaml'
    out = run('identify', fit, '--validate', check, '-o', model, '--json')
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout[:out.stdout.rindex('}') + 1])
    names = list(result['parameters'])
    # the hip's clearance (the profile's 2°: 4 samples of lost torque) is found, to a step
    assert names[-1] == 'k3' and 1.8 < result['hip_clearance_deg'] <= 2.4
    truth = ident.true_parameters(plant, clearance=True)
    estimate = np.array([result['parameters'][k]['estimate'] for k in names])
    std_error = np.array([result['parameters'][k]['std_error'] for k in names])
    base = 15
    nonzero = truth[:base] != 0
    relative = np.abs(estimate - truth)[:base][nonzero] / np.abs(truth[:base][nonzero])
    assert relative.max() < 0.02, dict(zip(np.array(names[:base])[nonzero], relative))
    friction = np.abs(estimate - truth)[base:base + 4] / truth[base:base + 4]
    assert friction.max() < 0.10, friction
    assert abs(estimate[19] - truth[19]) < 0.02 * truth[19]                 # g3
    assert abs(estimate[20] - truth[20]) < 0.10 * truth[20]                 # k3
    assert np.all(std_error > 0) and 1.0 < result['condition_number'] < 100.0
    for joint in ('knee', 'hip'):
        assert result['validation'][joint]['relative'] < 0.05
        assert result['validation'][joint]['nominal_relative'] > 0.10
    # the file: a parameter file that says where it came from, and a rigid chain
    values = read_parameter_file(model)
    text = model.read_text()
    assert ident.read_excitation(fit).sha256 in text and 'fit.mcap' in values['model.source']
    chain = ChainModel(values['model.masses'], values['model.lengths'], 9.81,
                       values['model.com_along'], values['model.com_across'],
                       values['model.inertia'])
    np.testing.assert_allclose(chain.base_parameters[nonzero], estimate[:base][nonzero],
                               rtol=2e-3)
    # and the hip's actuator, for the feedback linearization to compensate
    assert abs(values['controller.fl_torque_gain'][0] - truth[19]) < 0.02 * truth[19]
    assert values['controller.fl_viscous_friction'][0] == pytest.approx(max(0.0, estimate[16]))
    # the model closes the loop: inverted, the nominal model lets this robot fall
    sets = [f'--set={key}={json.dumps(value)}' for key, value in overrides.items()]
    outcomes = {}
    for label, profile in (('nominal', 'prototype'), ('identified', f'prototype,{model}')):
        out = run('simulate', 'paper_sim', '--profile', profile, '--json', *sets)
        assert out.returncode in (0, 1), out.stderr
        outcomes[label] = json.loads(out.stdout)
    assert outcomes['identified']['upright']
    assert outcomes['identified']['max_passive_excursion_deg'] < 12.0
    assert not (outcomes['nominal']['upright']
                and outcomes['nominal']['max_passive_excursion_deg'] < 12.0)


def test_study_twenty_robots_identified_and_balanced():
    target = load_scenario('paper_sim', profile='prototype')
    excitation = load_scenario('excitation', profile='prototype')
    entries = study.run_study(target, excitation, 20, 0.10, seed=0)
    summary = study.summary(entries)
    assert summary['identified_runs'] == 20
    assert summary['identified_within'] == 20 and summary['nominal_within'] < 20
    assert summary['base_worst_error'] < 0.02 and summary['friction_worst_error'] < 0.10


def _short_log(folder, name, overrides):
    scenario = load_scenario('excitation', {'timing.duration': 6.0, **overrides},
                             profile='prototype')
    path = folder / f'{name}.mcap'
    write_simulation(path, simulate(scenario))
    return path


def test_bad_logs_are_refused_with_one_line(tmp_path, draw):
    _, (fit, _), _, _ = draw
    no_dither = _short_log(tmp_path, 'nodither', {'controller.knee_dither_torque': 0.0})
    saturated = _short_log(tmp_path, 'saturated', {'limits.torque': [0.004, 0.004]})
    short = _short_log(tmp_path, 'short', {})
    other = tmp_path / 'bird5.mcap'
    write_simulation(other, simulate(load_scenario('bird5', {'timing.duration': 0.5})))
    no_torque = tmp_path / 'notorque.mcap'
    with LogWriter(no_torque, {'parameters': {'timing.sample_period': 0.002}}) as log:
        log.add_topic(ifc.JOINT_STATES, ifc.TYPES[ifc.JOINT_STATES])
        for k in range(100):
            log.write(ifc.JOINT_STATES, k * 2_000_000, cdr.encode_joint_state(
                k * 2_000_000, ifc.joint_names(3), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    truncated = tmp_path / 'truncated.mcap'
    truncated.write_bytes(fit.read_bytes()[:4000])
    for args, message in (
            ((no_dither,), 'not exciting enough: the knee torque has no excitation'),
            ((saturated,), 'saturated torques'),
            ((short,), 'too short'),
            ((fit, '--validate', other), 'another robot'),
            ((no_torque,), 'no applied torques'),
            ((truncated,), 'truncated.mcap'),
            ((tmp_path / 'missing.mcap',), 'missing.mcap')):
        out = run('identify', *args)
        assert out.returncode == 2, (args, out.stdout, out.stderr)
        assert message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_knee_dither_adds_its_windowed_sines_to_the_balancer_torque():
    plain = load_scenario('excitation', {'controller.knee_dither_torque': 0.0})
    dithered = load_scenario('excitation')
    q = np.array([dithered.q0])
    dq = np.zeros_like(q)
    differences = []
    for t in (0.0, 0.05, 3.3, 12.7, 39.99, 40.5):
        torques = [s.make_controller().torques(t, q, dq, np.zeros(1), np.zeros((1, 5)))[0]
                   for s in (plain, dithered)]
        differences.append(float(torques[1][0, 0] - torques[0][0, 0]))
    assert differences[0] == 0.0 and differences[-1] == 0.0   # before and after the window
    assert max(abs(d) for d in differences) > 1e-3
    assert max(abs(d) for d in differences) <= 8 * 0.003


def test_the_robot_reports_the_hip_torque_it_set_not_what_crossed_the_clearance():
    result = simulate(load_scenario('excitation', {'timing.duration': 4.0}, profile='prototype'))
    record = result.record
    np.testing.assert_array_equal(record.effort_measured[:, 1], record.effort[:, 1])   # knee
    lost = (record.effort[:, 2] == 0.0) & (record.effort_measured[:, 2] != 0.0)
    assert lost.sum() >= 8   # the samples of the clearance's crossings after reversals
    kept = ~lost & (record.effort[:, 2] != 0.0)
    np.testing.assert_array_equal(record.effort_measured[kept, 2], record.effort[kept, 2])


@pytest.mark.graph
def test_graph_run_with_an_identified_model_and_a_true_plant(draw, tmp_path):
    """Over the graph: a model file given by a relative path, the true plant by --set."""
    folder, (fit, _), _, overrides = draw
    assert run('identify', fit, '-o', tmp_path / 'robot.yaml').returncode == 0
    sets = [f'--set={key}={json.dumps(value)}' for key, value in overrides.items()]
    out = subprocess.run(CLI + ['run', 'paper_sim', '--profile', 'prototype,robot.yaml',
                                '--set', 'timing.duration=2.0', '--no-plots', '-o', 'run',
                                *sets], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    parameters = read_log(tmp_path / 'run' / 'paper_sim.mcap').parameters
    assert parameters['model.source'].startswith('identified on')
    assert parameters['plant.masses'] == overrides['plant.masses']
    assert parameters['scenario.profile'] == f'prototype,{tmp_path / "robot.yaml"}'
