"""Does ``valveid identify`` tell the truth when the model is imperfect? Known truths, richer
than every candidate model, identified with the defaults.

Run from the repository root::

    python benchmarks/honest_uncertainty.py [--cases A,A-holdout,...] [--workdir DIR]
        [--out benchmarks/results/honest_uncertainty.json]

Cases (every one SYNTHETIC, made as ``datasets/make_datasets.py`` makes rig dataset A: 20 kHz
sampling, probe offsets, white noise, a 0.3 deg encoder phase error; records at 1600, 2400 and
3000 camshaft rpm are identified):

* ``A``: the bundled ``rig_synthetic_A`` (8-mass spring, 2 um cam grinding error at 7 per rev);
* ``A-holdout``: the same with the 3000 rpm record held out and predicted from the posterior;
* ``spring12``: a 12-mass spring (no candidate has it) and the same grinding error;
* ``cam-3-11``: the 8-mass spring and another cam error, 3 um at 3 per rev and 1.5 um at 11 per
  rev, on the lift;
* ``rate2``: the 8-mass spring with a rate 2 % above the nominal one, identified with the rate
  as a measured input (``[known] spring_rate = 0.03``);
* ``rate2-unknown``: the same records with the rate held at its nominal value (a control);
* ``A-noise-K`` (K = 1, 2, ...): A's truth again, with other noise (seed ``200 + K``): whether
  A's own distances from the truth are its noise draw or a bias that every draw shares.

For each case: the selected candidate (and the cam-error score test's steps, with the
amplitudes' posteriors where a cam-error candidate was selected); alpha's and beta's posterior
median, standard deviation and 90 % interval against the truth; the truth train's no-follow
speed (a sweep of the truth itself, bisected to 10 rpm) against the predicted distribution; the
held-out coverages. A table is printed and everything is written as JSON; the rows of cases
not run keep their earlier results, each with its date.

``--selection-only`` runs the model choice alone (the candidates' least squares, criteria and
held-out scores, no MCMC) and writes its rows under ``"selection"``: which candidate each case
selects, with every candidate's alpha and beta and held-out difference.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import valveid
from valveid import datasets
from valveid.identification.fit_file import FitConfig, HoldoutConfig
from valveid.io.records import read_record
from valveid.kinematics.cam import CamProfile
from valveid.pipeline.identify import choose_model, identify

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "datasets"))
import make_datasets as md  # noqa: E402

SPEEDS = ("1600", "2400", "3000")
FREE = ("alpha", "beta", "c_cam", "c_tappet", "c_valve")
#: What ``--selection-only`` keeps of each candidate's row of the selection table.
SELECTION_KEYS = (
    "candidate",
    "tied",
    "log_likelihood",
    "held_out_score",
    "held_out_diff",
    "held_out_diff_se",
    "adequacy",
)
CASE_SEEDS = {"spring12": 101, "cam-3-11": 102, "rate2": 103}


def cam_with_error(harmonics: dict[int, float]) -> CamProfile:
    """The built-in cam with a lift error ``sum a_k sin(k theta)`` scaled by the lift."""
    nominal = valveid.Valvetrain.default().cam
    weight = nominal.lift_m / nominal.peak_lift_m
    error = sum(a * 1e-6 * np.sin(k * nominal.angle_rad) for k, a in harmonics.items())
    return CamProfile(
        nominal.angle_rad,
        nominal.lift_m + error * weight,
        nominal.base_circle_radius_m,
        name=f"built-in cam with error {harmonics}",
    )


def truth_train(case: str) -> tuple[valveid.Valvetrain, dict]:
    """The truth valve train and parameters of a case."""
    masses, harmonics, params = 8, {7: 2.0}, dict(md.TRUTH)
    if case == "spring12":
        masses = 12
    elif case == "cam-3-11":
        harmonics = {3: 3.0, 11: 1.5}
    elif case.startswith("rate2"):
        params["spring_rate"] = 1.02 * valveid.Valvetrain.default().parameters["spring_rate"]
    base = valveid.Valvetrain.default().variant({"spring.masses": masses})
    return valveid.Valvetrain(base.config, cam_with_error(harmonics)), params


def case_seed(case: str) -> int:
    """The noise seed of a case's generated records (``A-noise-K``: ``200 + K``)."""
    if case.startswith("A-noise-"):
        return 200 + int(case.removeprefix("A-noise-"))
    return CASE_SEEDS[case.removesuffix("-unknown")]


def records_of(case: str, workdir: Path) -> list[Path]:
    if case in ("A", "A-holdout"):
        folder = datasets.path("rig_synthetic_A")
    else:
        folder = workdir / "data" / case.removesuffix("-unknown")
        if not folder.is_dir():
            vt, params = truth_train(case)
            md.write_rig_records(
                folder,
                vt,
                params,
                np.random.default_rng(case_seed(case)),
                speeds=(1600.0, 2400.0, 3000.0),
            )
    return [folder / f"rec_{s}.csv" for s in SPEEDS]


def config_of(case: str) -> FitConfig:
    if case == "rate2":
        return FitConfig(free=list(FREE), known={"spring_rate": 0.03})
    if case == "A-holdout":
        return FitConfig(free=list(FREE), holdout=HoldoutConfig(speeds=(3000.0,)))
    return FitConfig(free=list(FREE))


def truth_no_follow(case: str) -> float | None:
    vt, params = truth_train("A" if case.startswith("A") else case)
    return vt.sweep(np.arange(3000.0, 4001.0, 100.0), params=params).no_follow_cam_rpm


def run_case(case: str, workdir: Path) -> dict:
    out = workdir / case
    start = time.perf_counter()
    identify(records_of(case, workdir), out, config=config_of(case), rng=1)
    wall = time.perf_counter() - start
    fit = json.loads((out / "fit.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    truth = dict(md.TRUTH)
    row: dict = {"case": case, "wall_s": wall}
    row["selected"] = fit["assessment"]["model_selection"]["selected"]
    for name in ("alpha", "beta"):
        p = summary["parameters"][name]
        row[name] = {
            "truth": truth[name],
            "median": p["median"],
            "std": p["std"],
            "q05": p["q05"],
            "q95": p["q95"],
            "z": (p["median"] - truth[name]) / p["std"],
            "inside_90": p["q05"] <= truth[name] <= p["q95"],
        }
    nf = summary["no_follow"]  # bracket quantiles; an end outside the sweep is None
    lo = -np.inf if nf["q05"] is None else nf["q05"]
    hi = np.inf if nf["q95"] is None else nf["q95"]
    true_nf = truth_no_follow(case)
    row["no_follow"] = {
        "truth": true_nf,
        "median": nf["median"],
        "q05": nf["q05"],
        "q95": nf["q95"],
        "draws": nf["draws"],
        "inside_90": bool(true_nf is not None and lo <= true_nf <= hi),
    }
    row["held_out_loso"] = [
        {"cam_rpm": h["cam_rpm"], "coverage": h["coverage"]} for h in fit["assessment"]["held_out"]
    ]
    if "held_out_posterior" in fit["assessment"]:
        row["held_out_posterior"] = fit["assessment"]["held_out_posterior"]["coverage"]
    row["adequacy"] = fit["assessment"]["adequacy"]["verdict"]
    row["converged"] = summary.get("converged")
    row["cam_error_test"] = fit["assessment"]["model_selection"].get("cam_error_test", [])
    row["cam_error"] = {
        n: {k: p[k] for k in ("median", "std", "q05", "q95")}
        for n, p in summary["parameters"].items()
        if n.startswith("cam_error_")
    }
    row["date"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    return row


def select_case(case: str, workdir: Path) -> dict:
    """The model choice of ``valveid identify`` on a case's records, without the posterior."""
    records = [read_record(p) for p in records_of(case, workdir)]
    config = config_of(case)
    train = [r for r in records if float(r.cam_rpm) not in config.holdout.speeds]
    start = time.perf_counter()
    _, _, table = choose_model(train, valveid.Valvetrain.default(), config, rng=1)
    return {
        "case": case,
        "wall_s": time.perf_counter() - start,
        "selected": table["selected"],
        "cam_error_test": table["cam_error_test"],
        "candidates": [
            {
                **{k: r[k] for k in SELECTION_KEYS},
                "alpha": r["estimates"]["alpha"],
                "beta": r["estimates"]["beta"],
            }
            for r in table["candidates"]
        ],
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _rpm(value: float | None) -> str:
    return "censored" if value is None else f"{value:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="A,A-holdout,spring12,cam-3-11,rate2,rate2-unknown")
    ap.add_argument("--workdir", type=Path, default=Path("benchmarks/results/honest_work"))
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/honest_uncertainty.json"))
    ap.add_argument("--selection-only", action="store_true", help="the model choice alone")
    args = ap.parse_args()
    # the cases not run now keep their rows (each row has its date)
    stored = json.loads(args.out.read_text()) if args.out.exists() else {}
    cases = args.cases.split(",")
    if args.selection_only:
        picks = [r for r in stored.get("selection", []) if r["case"] not in cases]
        for case in cases:
            row = select_case(case, args.workdir)
            picks.append(row)
            print(f"{case:14s} selected {row['selected']}  {row['wall_s']:.0f} s", flush=True)
            for c in row["candidates"]:
                behind = c["held_out_diff"]
                print(
                    f"    {c['candidate']:32s} alpha {c['alpha']:.5f} beta {c['beta']:.5f} "
                    f"held-out {c['held_out_score']:.5f}"
                    + (
                        ""
                        if behind is None
                        else f" ({behind:.1f} +- {c['held_out_diff_se']:.1f} behind)"
                    )
                    + f"; {c['adequacy']}",
                    flush=True,
                )
            _write(args.out, {**stored, "selection": picks})
        return
    earlier = stored.get("cases", [])
    rows = [r for r in earlier if r["case"] not in cases]
    for case in cases:
        row = run_case(case, args.workdir)
        rows.append(row)
        a, b, nf = row["alpha"], row["beta"], row["no_follow"]
        print(
            f"{case:14s} {row['selected']:16s} alpha {a['median']:.4f}+-{a['std']:.4f} "
            f"(z {a['z']:+.1f}, in90 {a['inside_90']})  beta {b['median']:.4f}+-{b['std']:.4f} "
            f"(z {b['z']:+.1f}, in90 {b['inside_90']})  no-follow truth {nf['truth']} "
            f"pred {_rpm(nf['q05'])}-{_rpm(nf['q95'])} (in90 {nf['inside_90']})  held-out "
            f"{[round(h['coverage'], 3) for h in row['held_out_loso']]} "
            f"{row.get('held_out_posterior', '')}  {row['wall_s']:.0f} s",
            flush=True,
        )
        _write(args.out, {**stored, "cases": rows})


def _write(path: Path, results: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(results, indent=2, default=float) + "\n")
    tmp.replace(path)


if __name__ == "__main__":
    main()
