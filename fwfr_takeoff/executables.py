"""The node executables of the package: name -> module (setup.py, `run`, the docs use this)."""

NODES = {
    'plant': 'fwfr_takeoff.nodes.plant',
    'gpi_observer': 'fwfr_takeoff.nodes.gpi_observer',
    'controller': 'fwfr_takeoff.nodes.controller',
    'trajectory': 'fwfr_takeoff.nodes.trajectory',
    'recorder': 'fwfr_takeoff.nodes.recorder',
    'replay': 'fwfr_takeoff.nodes.replay',
    'foxglove_live': 'fwfr_takeoff.nodes.foxglove_live',
}
