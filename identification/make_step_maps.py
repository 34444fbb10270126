"""Regenerate the synthetic step maps in step_maps/ (and the hidden plant's layer record), with their truth.

A step map (``NAME.csv`` + ``NAME.json``, the step-map format of README.md here) is
:func:`stickskid_ctrl.step_map` of a known plant on the hybrid plant, measured with a seeded
relative noise on every period's step (:meth:`stickskid_ctrl.StepData.from_map`); the sidecar's
``truth`` holds the Parameters that made it. Each has a skid record beside it (``NAME_skids.csv``,
:meth:`stickskid_ctrl.SkidRecord.simulate`): the position through 4 skids of 150 V at 9800 Hz,
forward, sampled at 100 MHz with 0.3 pm of seeded white noise. Running this script again rewrites
the same files (same seeds, same solver).

Run: ``python identification/make_step_maps.py``.
"""

import dataclasses
from pathlib import Path

import numpy as np

from stickskid_ctrl import (Experiment, Parameters, Sawtooth, SkidRecord, StepData, simulate_experiment, step_map,
                            with_layer_frequencies, write_record)

HERE = Path(__file__).resolve().parent / "step_maps"

DYNAMIC = Parameters.dynamic()
# the plant notebooks/step_modelling.ipynb keeps hidden: a stiffer transversal effect (1.5 MHz, still a whole
# number of periods in the 2 us fall), other dampings, a rougher contact and a weaker axial gain
HIDDEN = dataclasses.replace(with_layer_frequencies(DYNAMIC, 1.5e6, 0.008, 0.5e6, 0.004), mu_s=0.28, mu_c=0.21,
                             q33=0.96)

# name: (truth, amplitudes V, frequencies Hz, loads N, noise per step, seed, description)
STEP_MAPS = {
    "steps_dynamic": (DYNAMIC, np.linspace(0.0, 150.0, 31), (1000.0, 5000.0, 9800.0), (0.02,), 0.02, 11,
                      "Parameters.dynamic(), linear mode, 31 amplitudes x 3 frequencies x 2 directions"),
    "steps_hidden": (HIDDEN, np.array([0.0, 5, 10, 15, 20, 25, 30, 40, 60, 90, 120, 150]), (2000.0, 9800.0), (0.02,),
                     0.02, 12,
                     "the hidden plant of notebooks/step_modelling.ipynb, linear mode"),
}


# the skid record beside each map: drive, periods, sample rate (Hz), noise per sample (m)
RECORD = (Sawtooth(amplitude=150.0, frequency=9800.0), 4, 1e8, 3e-13)


def main(out=HERE, names=None):
    """Write the step maps `names` (default all) and the hidden plant's layer record into the folder `out`."""
    out = Path(out)
    for name, (truth, amps, freqs, loads, noise, seed, text) in STEP_MAPS.items():
        if names is not None and name not in names:
            continue
        m = step_map(truth, "linear", amps, freqs, loads, workers=1, progress=False)
        drive, periods, rate, sensor = RECORD
        rec = SkidRecord.simulate(dataclasses.replace(truth, N=loads[0]), "linear", drive, periods=periods,
                                  sample_rate=rate, noise_std=sensor, seed=seed + 100)
        data = dataclasses.replace(StepData.from_map(m, noise=noise, seed=seed), skid_record=rec)
        data.meta["description"] = (f"synthetic ({text}): {100 * noise:g} % Gaussian noise on every period's step; "
                                    f"the skid record with {sensor * 1e12:g} pm of white noise per sample")
        path = out / f"{name}.csv"
        data.write(path, truth=truth)
        ths = ", ".join(f"{t['amplitude']:.2f}" for t in data.thresholds)
        print(f"{path.name}: {data.step.size} rows; thresholds {ths} V; {path.stat().st_size / 1024:.0f} kB")
    if names is not None and "free_multisine_hidden" not in names:
        return
    # the hidden plant's logged response: the layer identified from it (identify_piezo)
    rec = simulate_experiment(HIDDEN, Experiment(duration=0.6e-3), seed=13)
    rec.sensor["description"] = "synthetic (the hidden plant's actuator free of the spindle, 10 V multisine, 1 % noise)"
    path = out / "free_multisine_hidden.csv"
    write_record(rec, path, digits=6)
    print(f"{path.name}: {rec.t.size} samples of {', '.join(rec.signal_names)}; {path.stat().st_size / 1024:.0f} kB")


if __name__ == "__main__":
    main()
