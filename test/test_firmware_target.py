"""The firmware on its target: the board's image for the Cortex-M4, the core's tests under QEMU."""
import re
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
FIRMWARE = REPO / 'firmware'


@pytest.fixture(scope='module')
def toolchain():
    """Install the Arm toolchain and QEMU where they are missing (apt), or fail saying so."""
    result = subprocess.run(['bash', str(REPO / 'scripts' / 'arm_toolchain.sh')],
                            capture_output=True, text=True, timeout=1200)
    assert result.returncode == 0, result.stdout + result.stderr


def make(target, build):
    return subprocess.run(['make', '-C', str(FIRMWARE), target, f'BUILD={build}'],
                          capture_output=True, text=True, timeout=900)


def test_board_image_builds_without_warnings_and_fits(toolchain, tmp_path):
    out = make('arm', tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'warning' not in out.stderr.lower(), out.stderr
    use = re.search(r'flash (\d+) of 524288 bytes .* RAM (\d+) of 131072 bytes', out.stdout)
    assert use, out.stdout
    flash, ram = int(use.group(1)), int(use.group(2))
    assert 2000 < flash < 64 * 1024 and 500 < ram < 16 * 1024, out.stdout
    image = tmp_path / 'arm' / 'fwfr_nucleo_f446re.bin'
    assert flash - 64 <= image.stat().st_size <= flash + 64
    vectors = image.read_bytes()[:8]   # the stack's top in RAM, a Thumb reset address
    stack, reset = int.from_bytes(vectors[:4], 'little'), int.from_bytes(vectors[4:], 'little')
    assert stack == 0x20020000 and 0x08000000 < reset < 0x08080000 and reset & 1


def test_the_pc_link_rate_is_a_build_option_within_2_percent(toolchain, tmp_path):
    """921600 bit/s: 42 MHz / 46 = 913 043 (-0.9 %); 3 Mbit/s: a divider under 16, refused."""
    faster = subprocess.run(['make', '-C', str(FIRMWARE), 'arm', f'BUILD={tmp_path}',
                             'PC_BAUD=921600'], capture_output=True, text=True, timeout=900)
    assert faster.returncode == 0, faster.stdout + faster.stderr
    assert (tmp_path / 'arm-921600' / 'fwfr_nucleo_f446re.bin').is_file()
    refused = subprocess.run(['make', '-C', str(FIRMWARE), 'arm', f'BUILD={tmp_path}',
                              'PC_BAUD=3000000'], capture_output=True, text=True, timeout=900)
    assert refused.returncode != 0 and 'pc_baud_within_2_percent' in refused.stderr


def test_core_passes_the_shared_vectors_on_a_cortex_m4_under_qemu(toolchain, tmp_path):
    out = make('qemu-test', tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert re.search(r'vectors: (\d+); all passed', out.stdout), out.stdout
    assert 'fuzz: 200000 random or mutated frames fed' in out.stdout, out.stdout


def test_the_pil_image_builds_without_warnings(toolchain, tmp_path):
    """The same board's firmware for QEMU's STM32F4 (board.c's seams, firmware/pil/)."""
    out = make('pil', tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'warning' not in out.stderr.lower(), out.stderr
    assert (tmp_path / 'pil' / 'fwfr_nucleo_f446re_pil.elf').is_file()


def test_the_c_core_is_clean_under_address_and_undefined_behaviour_sanitizers(tmp_path):
    """The host tests and 10⁶ fuzzed frames with ASan and UBSan: a finding aborts them."""
    out = make('sanitize', tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'all passed' in out.stdout and 'fuzz: 1000000' in out.stdout, out.stdout
    assert 'runtime error' not in out.stderr and 'AddressSanitizer' not in out.stderr
