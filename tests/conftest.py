"""Shared fixtures: named plants drawn from the wide box of plausible devices."""

import dataclasses
import importlib.util
import os
from pathlib import Path
from types import SimpleNamespace

# one BLAS thread: the fits' small factorisations (an SVD of a 4000 x 10 Jacobian, 1 ms alone)
# wait up to 0.3 s for their threads when other processes hold the cores; set before numpy loads
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402

from stickskid_ctrl import Parameters  # noqa: E402
from stickskid_ctrl.ident.experiment import with_layer_frequencies  # noqa: E402
from stickskid_ctrl.positioning.controller import PositioningController  # noqa: E402


def _plant(f1, z1, f2, z2, **fields):
    """Parameters.dynamic() with these fields and layer resonances (Hz, damping ratios)."""
    return with_layer_frequencies(dataclasses.replace(Parameters.dynamic(), **fields), f1, z1, f2, z2)


@pytest.fixture(scope="session")
def wide_box():
    """Plants of the wide box (layer f1 200 kHz-1.2 MHz, f2/f1 0.4-0.9, zeta 0.01-0.1, sigma1 0.3-300 s/m,
    N 0.5-3x, q31 0.5-1, other geometries), each chosen for what it shows."""
    return SimpleNamespace(
        # the skid outlasts the 2 us lull by about 8 us, both directions
        late=_plant(546970, 0.0808, 482261, 0.0808, sigma1=0.7, N=0.0117, q31=0.85),
        # two skids per abrupt slope in linear mode
        two_skids=_plant(826634, 0.0164, 671254, 0.0218, e=0.0005632, ri=0.001137, q31=0.7877, rs=0.0004066,
                         m=5.605e-07, J_C=3.708e-14, J_O=1.497e-10, R=0.01593, N=0.0109, sigma1=0.5402),
        # a light load on a lightly damped axial layer: once skidding it never sticks again
        slider=_plant(645792, 0.0852, 361383, 0.0159, e=0.0006515, ri=0.0008318, q31=0.8608, rs=0.0007383,
                      m=3.355e-06, J_C=7.316e-13, J_O=1.069e-09, R=0.01711, N=0.0243, sigma1=33.33),
        # the default fall rings this layer for 26 us; a fall of whole mode periods does not
        ringing=_plant(526939, 0.0439, 241955, 0.0532, e=0.0003961, ri=0.0008161, q31=0.9352, rs=0.0005012,
                       m=1.05e-06, J_C=1.055e-13, J_O=2.214e-10, R=0.01402, N=0.03408, sigma1=1.825),
        # a linear push-pull residual (rs q33 d33 / ri + q31 d31) that nearly cancels: 6.1e-12 m/V, and
        # -9.8e-12 m/V with q33 9.5 % lower
        residual=_plant(1102899, 0.09858, 954878, 0.01397, e=0.0007255, ri=0.001464, q31=0.7661, rs=0.0004889,
                        m=9.743e-07, J_C=9.317e-14, J_O=9.146e-11, R=0.009194, N=0.03521, sigma1=70.85),
    )


@pytest.fixture(scope="session")
def late_controller(wide_box):
    """The default controller designed on the wide box's late-skid plant (a few seconds: designed once)."""
    return PositioningController(wide_box.late)


@pytest.fixture(scope="session")
def identification_script():
    """A loader: ``identification_script(name)`` is the module of ``identification/NAME.py`` (a dataset generator)."""
    here = Path(__file__).resolve().parents[1] / "identification"

    def load(name):
        spec = importlib.util.spec_from_file_location(name, here / f"{name}.py")
        script = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(script)
        return script

    return load
