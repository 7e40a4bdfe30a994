"""`pil`: the board's own firmware image under QEMU, the plant on its USART3, the real bridge."""
from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ...children import ends_with_parent
from ...core.bridge.calibration import CalibrationError, calibration_from_parameters
from ...core.sim import parameters as P
from ...core.sim.parameters import ConfigError
from ...core.sim.scenario import hardware_config_path
from ...hardware.firmware import FirmwareBuildError
from .common import (add_scenario_arguments, bridge_config_with, output_folder,
                     scenario_from_args)

CLI = [sys.executable, '-m', 'fwfr_takeoff.tools.cli']
F446_HZ = 84_000_000   # the port's system clock (board.h BOARD_SYSCLK_HZ)
# the bridge's link timing for an image under QEMU: the image keeps its cycle in virtual
# time, but QEMU and the plant share the host, which a busy minute can stall for longer
# than a board's link ever goes quiet (serial.stale_s 0.2 s took the link down and up 6
# times in 4 s beside a test suite); the image's own watchdog still acts in its cycles
PIL_LINK = {'serial.stale_s': 2.0, 'serial.handshake_s': 10.0}


class _PlantThread(threading.Thread):
    """Serve the image's sensors and drives; keep what ended it."""

    def __init__(self, plant, link):
        super().__init__(daemon=True)
        self.plant, self.link = plant, link
        self.stopping = False
        self.error: str | None = None

    def run(self):
        try:
            self.plant.serve(self.link, stop=lambda: self.stopping)
            if not self.stopping:
                self.error = 'the image closed its plant link (USART3)'
        except Exception as exc:   # anything: the run must end with the torques off, said
            self.error = f'the plant stopped answering the image: {exc}'
        finally:
            self.link.close()   # QEMU drops what the image writes to a closed USART3


def _fault(server, qemu) -> str:
    """Say what ended the loop: QEMU gone (its USART3 closes with it), or the plant."""
    try:
        code = qemu.process.wait(timeout=0.5)
    except subprocess.TimeoutExpired:
        return server.error
    return f'QEMU exited (code {code}): the image and its ports are gone'


def _forwarded(args) -> list:
    out = [args.scenario]
    if args.profile:
        out += ['--profile', args.profile]
    for item in args.set or []:
        out += ['--set', item]
    return out


def _print_costs(plant) -> None:
    costs = plant.cost_instructions()
    if not costs.size:
        print('pil: the image reported no cycle cost')
        return
    median, p99, worst = np.median(costs), np.percentile(costs, 99), costs.max()
    print(f'pil: the cycle on the target, {costs.size} cycles (QEMU icount: instructions, '
          f'less the waits for the plant): median {median:.0f}, p99 {p99:.0f}, worst '
          f'{worst:.0f}; at the F446\'s {F446_HZ / 1e6:g} MHz (about one instruction a clock '
          f'with its flash accelerator) the worst is {worst / F446_HZ * 1e6:.0f} µs of the '
          f'cycle, before the SPI, ADC and hip-drive waits that QEMU does not time')


def cmd_pil(args) -> int:
    from ...hardware import pil
    scenario = scenario_from_args(args)
    if scenario.model.n != 3:
        raise ConfigError(f'the Nucleo carries 3 joints; scenario {scenario.name} has '
                          f'{scenario.model.n}')
    try:
        calibration = calibration_from_parameters(
            P.read_parameter_file(hardware_config_path(args.bridge_config)))
    except CalibrationError as exc:
        raise ConfigError(str(exc)) from None
    out = output_folder(args.output or Path('runs') / f'pil_{scenario.name}')
    bridge_config = bridge_config_with(args.bridge_config, PIL_LINK, out / 'bridge.yaml')
    try:
        image = Path(args.image) if args.image else pil.build_image()
    except FirmwareBuildError as exc:
        print(f'fwfr-takeoff: error: the PIL image does not build: {exc}', file=sys.stderr)
        return 2
    if not image.is_file():
        raise ConfigError(f'--image {image}: no such file')
    qemu = pil.Qemu(image, out)
    stops_at = None if args.plant_stops_at is None else \
        round(args.plant_stops_at / scenario.sample_period)
    plant = pil.PilPlant(scenario, calibration, args.seed, stops_at)
    server = None
    run = None
    try:
        try:
            link = qemu.connect_plant()
        except pil.PilError as exc:
            print(f'fwfr-takeoff: error: {exc}', file=sys.stderr)
            return 2
        server = _PlantThread(plant, link)
        server.start()
        port = out / 'nucleo'
        pil.link_port(qemu.port, port)
        print(f'pil: {image.name} under QEMU (netduinoplus2, -icount shift=0): USART2 at '
              f'{qemu.port} ({port}), USART3 the plant; {qemu.log_path}', flush=True)
        run = subprocess.Popen(CLI + ['run', *_forwarded(args), '--hardware', str(port),
                                      '--bridge-config', str(bridge_config), '-o', str(out)]
                               + (['--no-plots'] if args.no_plots else []),
                               preexec_fn=ends_with_parent(signal.SIGTERM))
        fault = None
        while run.poll() is None:
            time.sleep(0.1)
            if fault is None and (server.error or qemu.process.poll() is not None):
                fault = _fault(server, qemu)
                print(f'pil: {fault}; the run stops with the torques off, its log kept',
                      file=sys.stderr, flush=True)
                # SIGTERM, not SIGINT: a process started in the background of a script
                # inherits SIGINT ignored (the run once went on for minutes after one)
                run.send_signal(signal.SIGTERM)
        code = run.wait()
        print(f'pil: the plant served {plant.cycles} cycles of the image')
        _print_costs(plant)
        if args.truth:
            np.savez(args.truth, **plant.true_states())
            print(f'pil: the true state of every cycle in {args.truth}')
        return 1 if fault and code == 0 else code
    finally:
        if run is not None and run.poll() is None:
            run.send_signal(signal.SIGTERM)
            run.wait(timeout=60)
        if server is not None:
            server.stopping = True
            server.join(timeout=2)
        qemu.stop()


def register(sub) -> None:
    text = ('firmware in the loop: the NUCLEO-F446RE\'s own image (make -C firmware pil) under '
            'QEMU\'s emulated STM32F4, the robot\'s sensors and drives simulated on its USART3, '
            'and `fwfr-takeoff run SCENARIO --hardware` on its USART2, as on the bench; the run '
            'is recorded to MCAP; prints the cycle\'s cost on the target')
    p = sub.add_parser('pil', help=text, description=text)
    add_scenario_arguments(p)
    p.add_argument('--bridge-config', default='prototype', metavar='NAME|FILE',
                   help='the calibration: how the simulated sensors are mounted and how the '
                        'bridge reads them (config/hardware/)')
    p.add_argument('--seed', type=int, default=0, help='seed of the sensors\' noise')
    p.add_argument('-o', '--output', metavar='DIR',
                   help='the run\'s folder (default runs/pil_SCENARIO): the log, qemu.log')
    p.add_argument('--truth', metavar='FILE.npz',
                   help='write the robot\'s true state at every cycle (arrays cycle, q, dq)')
    p.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    p.add_argument('--image', metavar='ELF',
                   help='run this image instead of building the PIL image (another '
                        'board\'s PIL build)')
    p.add_argument('--plant-stops-at', type=float, metavar='S',
                   help='fault injection: the plant stops answering the image after S s of '
                        'its cycles (the image reads encoder errors and turns the torques off)')
    p.set_defaults(func=cmd_pil)
