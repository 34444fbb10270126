"""Regenerate the synthetic datasets of this folder, with their known truth.

Each dataset is a record (``NAME.csv`` + ``NAME.json``, the format of
README.md here) simulated by :func:`stickskid_ctrl.simulate_experiment` from
the hybrid plant, with seeded sensor noise; the sidecar's ``truth`` holds
the Parameters that made it. Running this script again rewrites the same
files (same seeds, same solver).

Run: ``python identification/make_datasets.py``.
"""

from pathlib import Path

import dataclasses

from stickskid_ctrl import (
    Excitation,
    Experiment,
    Parameters,
    Sensor,
    simulate_experiment,
    with_layer_frequencies,
    write_record,
)

HERE = Path(__file__).resolve().parent

DYNAMIC = Parameters.dynamic()
# another plausible layer: 2 mm and 4.7 mm of PIC 151 (N1 = 1500 Hz m), a
# lower mechanical quality factor (Qm = 50 and 62)
OTHER = with_layer_frequencies(DYNAMIC, 750e3, 0.01, 320e3, 0.008)
# a layer tuned to nothing, for the lab log
LAB = with_layer_frequencies(DYNAMIC, 640e3, 0.03, 410e3, 0.03)
LAB_SENSOR = Sensor(bandwidth=2.5e6, delay=0.5e-6, offset=0.05, drift=0.02, noise_pole=0.95)

# 0.6 ms at 5 MHz: 3001 samples, 9 decay times of the 500 kHz mode
DATASETS = {
    "free_multisine_dynamic": (
        DYNAMIC,
        Experiment(excitation=Excitation("multisine", amplitude=10.0), duration=0.6e-3, signals=("dx_C", "dz")),
        1,
        "actuator free of the spindle, 10 V multisine 5 kHz..2 MHz, 1 % noise",
    ),
    "stick_chirp_dynamic": (
        DYNAMIC,
        Experiment(condition="stick", mode="linear", excitation=Excitation("chirp", amplitude=0.05),
                   duration=0.6e-3, signals=("dz", "x")),
        2,
        "rolling in stick on the spindle (linear mode), 0.05 V chirp 5 kHz..2 MHz, 1 % noise",
    ),
    "free_prbs_other": (
        OTHER,
        Experiment(excitation=Excitation("prbs", amplitude=10.0, f_max=2.5e6), duration=0.6e-3,
                   signals=("dx_C", "phi"), noise=0.05),
        3,
        "actuator free of the spindle, 10 V PRBS clocked at 2.5 MHz, 5 % noise, a 750 kHz / 320 kHz layer",
    ),
    "lab_multisine": (
        LAB,
        Experiment(duration=0.6e-3, log_start=0.2e-3, noise=0.02, sensor=LAB_SENSOR),
        4,
        "actuator free of the spindle, 10 V multisine 5 kHz..2 MHz, logged 0.2 ms into the drive; sensors of "
        "2.5 MHz (first order), 0.5 us late, offset 5 % and drift 2 % of the range, AR(1) noise (pole 0.95) at 2 %",
    ),
}


def main(out=HERE, names=None):
    """Write the datasets `names` (default all) into the folder `out`."""
    for name, (truth, experiment, seed, text) in DATASETS.items():
        if names is not None and name not in names:
            continue
        rec = simulate_experiment(truth, experiment, seed=seed)
        if experiment.sensor == Sensor() and not experiment.log_start:
            rec.sensor["description"] = f"synthetic ({text}): white Gaussian noise on every signal"
        else:  # what the lab knows: the log did not start at rest; the rest is for the fit to find
            rec.sensor["description"] = f"synthetic ({text})"
            rec = dataclasses.replace(rec, starts_at_rest=False)
        path = Path(out) / f"{name}.csv"
        write_record(rec, path, digits=6)
        (f1, z1), (f2, z2) = truth.layer_frequencies()
        print(f"{path.name}: {rec.t.size} samples of {', '.join(rec.signal_names)}; truth f1 {f1:.6g} Hz "
              f"zeta1 {z1:.4g}, f2 {f2:.6g} Hz zeta2 {z2:.4g}; {path.stat().st_size / 1024:.0f} kB")


if __name__ == "__main__":
    main()
