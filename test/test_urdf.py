"""The URDF of the chain: read by an independent parser, its kinematics and masses the model's."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from urdf_parser_py.urdf import URDF

from fwfr_takeoff.core.contract import joint_names
from fwfr_takeoff.core.dynamics.model import ChainModel
from fwfr_takeoff.core.dynamics.urdf import urdf_text
from fwfr_takeoff.core.sim.scenario import available_scenarios, load_scenario

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, '-m', 'fwfr_takeoff.tools.cli']


def _rotation(rpy):
    """R = Rz(yaw) Ry(pitch) Rx(roll), URDF's fixed-axis roll-pitch-yaw."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _about(axis, angle):
    """Rodrigues: the rotation by angle about the unit axis."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


def link_poses(robot, angles: dict) -> dict:
    """{link: (R, p)} in base_link's frame, composed from the parsed joints alone."""
    poses = {robot.get_root(): (np.eye(3), np.zeros(3))}
    pending = list(robot.joints)
    while pending:
        joint = next(j for j in pending if j.parent in poses)
        pending.remove(joint)
        rotation, position = poses[joint.parent]
        origin_r = _rotation(joint.origin.rpy if joint.origin else (0, 0, 0))
        origin_p = np.array(joint.origin.xyz if joint.origin else (0, 0, 0))
        turn = _about(joint.axis, angles[joint.name]) if joint.type == 'revolute' else np.eye(3)
        poses[joint.child] = (rotation @ origin_r @ turn, position + rotation @ origin_p)
    return poses


def check_against_model(text: str, model: ChainModel, seed: int = 0) -> None:
    robot = URDF.from_xml_string(text)
    names = joint_names(model.n)
    revolute = [j for j in robot.joints if j.type == 'revolute']
    assert [j.name for j in revolute] == names
    links = [f'link{i + 1}' for i in range(model.n)]
    by_name = {link.name: link for link in robot.links}
    assert [by_name[name].inertial.mass for name in links] == model.masses.tolist()
    assert [by_name[name].inertial.inertia.iyy for name in links] == model.inertia.tolist()
    rng = np.random.default_rng(seed)
    for q in rng.uniform(-np.pi, np.pi, (20, model.n)):
        poses = link_poses(robot, dict(zip(names, q)))
        # the model's plane (x, y) is the URDF's (x, z)
        joints = np.array([poses[name][1][[0, 2]] for name in links[1:] + ['tip']])
        assert np.allclose(joints, model.joint_positions(q), atol=1e-12)
        assert all(abs(poses[name][1][1]) < 1e-15 for name in links)   # in the plane
        coms = np.array([(poses[name][0] @ by_name[name].inertial.origin.xyz
                          + poses[name][1])[[0, 2]] for name in links])
        assert np.allclose(coms, model.com_positions(q), atol=1e-12)


@pytest.mark.parametrize('scenario', available_scenarios())
def test_the_urdf_of_each_scenario_has_the_models_kinematics_and_masses(scenario):
    loaded = load_scenario(scenario)
    check_against_model(loaded.urdf(), loaded.model)
    check_against_model(loaded.urdf(plant=True), loaded.plant_model)


def test_an_identified_model_with_centres_across_and_inertias_too(tmp_path):
    """As an identified model file gives it: laid over the scenario like a profile."""
    model_file = tmp_path / 'my_robot.yaml'
    model_file.write_text('/**:\n  ros__parameters:\n    model:\n'
                          '      masses: [0.16, 0.024, 0.031]\n'
                          '      lengths: [0.071, 0.133, 0.153]\n'
                          '      com_along: [0.064, 0.120, 0.140]\n'
                          '      com_across: [0.002, -0.004, 0.006]\n'
                          '      inertia: [1.0e-5, 2.0e-5, 6.0e-5]\n')
    out = tmp_path / 'robot.urdf'
    done = subprocess.run(CLI + ['urdf', 'paper_sim', '--profile', f'prototype,{model_file}',
                                 '-o', str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    model = load_scenario('paper_sim', profile=f'prototype,{model_file}').model
    assert model.inertia.tolist() == [1.0e-5, 2.0e-5, 6.0e-5]
    check_against_model(out.read_text(), model, seed=1)


def test_the_shipped_urdfs_are_what_the_command_writes_today():
    """urdf/<scenario>.urdf, installed under share/fwfr_takeoff/urdf: never stale."""
    shipped = sorted(p.stem for p in (REPO / 'urdf').glob('*.urdf'))
    assert shipped == available_scenarios()
    for name in shipped:
        assert (REPO / 'urdf' / f'{name}.urdf').read_text() == load_scenario(name).urdf(), \
            f'urdf/{name}.urdf is stale: fwfr-takeoff urdf {name} -o urdf/{name}.urdf'


def test_bad_input_is_one_line_and_no_file():
    with pytest.raises(ValueError, match='batch'):
        urdf_text(ChainModel(np.ones((2, 3)), np.ones((2, 3))), 'x', joint_names(3), [1, 1])
    with pytest.raises(ValueError, match='3 joints need 3 names and 2 torque limits'):
        urdf_text(ChainModel(np.ones(3), np.ones(3)), 'x', joint_names(3), [1])
    done = subprocess.run(CLI + ['urdf', 'paper_sim', '-o', '/no/such/folder/robot.urdf'],
                          capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.count('\n') == 1, done.stderr
    assert 'does not exist' in done.stderr and not Path('/no/such/folder').exists()
