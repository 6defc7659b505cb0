"""Typed, serialisable results of an identification: least squares and MCMC.

:class:`SamplingResult` is what :func:`valveid.identification.mcmc.run_until_converged`
returns. :class:`FitResult` is what :func:`valveid.identification.least_squares.minimize`
returns. Its JSON form (:meth:`FitResult.to_json`) has the top-level keys ``parameters`` (name ->
``{"value", "stderr", "bounds"}``), ``correlation``, ``fisher_eigenvalues``,
``condition_number``, ``noise``, ``aic``, ``bic``, ``record_rms``, ``identifiability``,
``success``, ``message``, then ``chi_square``, ``ndata``, ``fisher_weakest_direction``,
``n_evaluations``, ``n_failures``, ``problem``, ``starts``, ``seed``, ``version`` and
``assessment``.
Non-finite numbers (a standard error that could not be computed) are written as ``null`` and
read back as NaN, so the file is strict JSON.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from valveid import defaults
from valveid.identification.fit_schema import check_fit_document
from valveid.io.atomic import atomic_write_text
from valveid.io.file_checks import MAX_FIT_BYTES
from valveid.io.json_file import dumps, read_json
from valveid.io.records import record_files
from valveid.io.schema import Where

if TYPE_CHECKING:
    import pandas as pd

    from valveid.identification.problem import Problem

FORMAT = "valveid-fit/1"


@dataclass(frozen=True)
class FitResult:
    """A least-squares identification with its uncertainty and identifiability diagnostics.

    Attributes
    ----------
    names : list of str
        Free parameters (registry names, then nuisance names).
    values, stderr : dict of str to float
        Best estimate and standard error (NaN where it could not be computed, ``inf`` where
        the data carry no information on the parameter).
    bounds : dict of str to tuple of float
        Search box.
    correlation : list of list of float
        Correlation matrix in the order of ``names``.
    fisher_eigenvalues : list of float
        Eigenvalues (ascending) of the Fisher information of the box-scaled parameters.
    condition_number : float
    fisher_weakest_direction : dict of str to float
        Unit eigenvector of the smallest eigenvalue.
    noise : dict
        The noise model of the final fit (:meth:`NoiseModel.to_dict
        <valveid.identification.likelihood.NoiseModel.to_dict>`): ``kind``, ``nu``, the
        ``given`` sigmas by channel and under ``groups`` one row per record and channel
        (``record``, ``channel``, ``n``, ``sigma``, ``given``).
    chi_square : float
        Sum of squared weighted residuals at the optimum.
    ndata : int
    aic, bic : float
        Akaike's and Schwarz's criteria from the records' log likelihood with each record and
        channel's noise at its maximum-likelihood value, comparable across models fitted to
        the same records (:mod:`valveid.identification.criteria`).
    record_rms : list of dict
        Per record: ``record`` (index), ``path`` (file name), ``cam_rpm`` and the residual RMS per
        channel (channel units).
    starts : list of dict
        Every start: ``start`` and ``value`` (name -> value), ``chi_square`` (under the final
        noise), ``success``, ``message``, ``nfev``.
    identifiability : dict
        name -> ``{"verdict", "reasons", ...}`` (:func:`~valveid.identification.
        identifiability.verdicts`), with the profile curve when computed.
    success : bool
    message : str
    n_evaluations, n_failures : int
        Parameter sets solved through all speeds, and those whose solve failed.
    seed : int or None
        The integer seed, when one was given.
    assessment : dict
        How well the model does, where assessed: ``criteria`` (log likelihood, ``k``, ``n``,
        AIC, AICc, BIC), and from ``valveid identify`` ``model_selection`` (every candidate's
        criteria, held-out score and the rule that chose), ``adequacy``
        (:mod:`valveid.identification.adequacy`) and ``held_out``
        (:mod:`valveid.identification.holdout`).
    problem_definition : dict
        :meth:`Problem.to_dict` of the final problem (with the noise used).
    version : str
        valveid version that made the result.
    base_dir : str or None
        Directory that relative paths in ``problem_definition`` refer to (set by
        :meth:`from_json` to the file's directory).
    """

    names: list[str]
    values: dict[str, float]
    stderr: dict[str, float]
    bounds: dict[str, tuple[float, float]]
    correlation: list[list[float]]
    fisher_eigenvalues: list[float]
    condition_number: float
    noise: dict[str, Any]
    chi_square: float
    ndata: int
    aic: float
    bic: float
    record_rms: list[dict[str, Any]]
    starts: list[dict[str, Any]]
    identifiability: dict[str, dict[str, Any]]
    success: bool
    message: str
    n_evaluations: int
    n_failures: int
    seed: int | None
    problem_definition: dict[str, Any]
    version: str
    fisher_weakest_direction: dict[str, float] = field(default_factory=dict)
    assessment: dict[str, Any] = field(default_factory=dict)
    base_dir: str | None = field(default=None, compare=False)

    @property
    def verdicts(self) -> dict[str, str]:
        """name -> ``"identifiable"`` / ``"poorly identified"`` / ``"not identifiable"``."""
        return {n: d["verdict"] for n, d in self.identifiability.items()}

    def channel_sigma(self) -> dict[str, float]:
        """Per channel, the fitted sigma pooled over the records,
        ``sqrt(sum n_g sigma_g^2 / sum n_g)``: the noise to expect on a new record."""
        sums: dict[str, list[float]] = {}
        for g in self.noise["groups"]:
            n = float(g["n"]) if g.get("n") else 1.0
            acc = sums.setdefault(g["channel"], [0.0, 0.0])
            acc[0] += n * float(g["sigma"]) ** 2
            acc[1] += n
        return {c: math.sqrt(ss / n) for c, (ss, n) in sums.items()}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict in the documented layout (non-finite numbers kept as floats)."""
        return {
            "format": FORMAT,
            "parameters": {
                n: {
                    "value": self.values[n],
                    "stderr": self.stderr[n],
                    "bounds": list(self.bounds[n]),
                }
                for n in self.names
            },
            "correlation": self.correlation,
            "fisher_eigenvalues": self.fisher_eigenvalues,
            "condition_number": self.condition_number,
            "noise": self.noise,
            "aic": self.aic,
            "bic": self.bic,
            "record_rms": self.record_rms,
            "identifiability": self.identifiability,
            "success": self.success,
            "message": self.message,
            "chi_square": self.chi_square,
            "ndata": self.ndata,
            "fisher_weakest_direction": self.fisher_weakest_direction,
            "n_evaluations": self.n_evaluations,
            "n_failures": self.n_failures,
            "problem": self.problem_definition,
            "starts": self.starts,
            "seed": self.seed,
            "version": self.version,
            "assessment": self.assessment,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FitResult:
        """Inverse of :meth:`to_dict` (``null`` numbers become NaN)."""
        params = d["parameters"]
        names = list(params)
        return cls(
            names=names,
            values={n: _num(params[n]["value"]) for n in names},
            stderr={n: _num(params[n]["stderr"]) for n in names},
            bounds={
                n: (float(params[n]["bounds"][0]), float(params[n]["bounds"][1])) for n in names
            },
            correlation=[[_num(v) for v in row] for row in d["correlation"]],
            fisher_eigenvalues=[_num(v) for v in d["fisher_eigenvalues"]],
            condition_number=_num(d["condition_number"]),
            noise=d["noise"] if "noise" in d else _old_noise(d["noise_sigma"]),
            chi_square=_num(d.get("chi_square")),
            ndata=int(d.get("ndata", 0)),
            aic=_num(d["aic"]),
            bic=_num(d["bic"]),
            record_rms=d["record_rms"],
            starts=d.get("starts", []),
            identifiability=d["identifiability"],
            success=bool(d["success"]),
            message=str(d["message"]),
            n_evaluations=int(d.get("n_evaluations", 0)),
            n_failures=int(d.get("n_failures", 0)),
            seed=d.get("seed"),
            problem_definition=d.get("problem", {}),
            version=str(d.get("version", "")),
            fisher_weakest_direction=d.get("fisher_weakest_direction", {}),
            assessment=d.get("assessment", {}),
        )

    def to_json(self, path: str | os.PathLike[str]) -> None:
        """Write the result atomically as strict JSON (non-finite numbers as ``null``).

        Record and valve-train paths are written relative to the file's directory.
        """
        from valveid.identification.problem import rebase_paths

        d = self.to_dict()
        if d["problem"]:
            d["problem"] = rebase_paths(d["problem"], Path(path).resolve().parent)
        atomic_write_text(Path(path), dumps(d, indent=2) + "\n")

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> FitResult:
        """Read a result written by :meth:`to_json`.

        Raises
        ------
        MissingFileError
            If the file does not exist.
        InputFileError
            If it is not a regular file within :data:`~valveid.io.file_checks.MAX_FIT_BYTES`,
            not JSON, or not a valveid fit result
            (:func:`~valveid.identification.fit_schema.check_fit_document` names the key).
        """
        path = Path(path)
        d = read_json(path, "fit result", MAX_FIT_BYTES)
        where = Where(str(path), "fit result")
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise where.fail(f"not a valveid fit result (format {FORMAT!r})")
        check_fit_document(where, d)
        return dataclasses.replace(cls.from_dict(d), base_dir=str(path.resolve().parent))

    def input_files(self, base_dir: str | os.PathLike[str] | None = None) -> list[tuple[Path, str]]:
        """The files the fitted problem reads (records and their sidecars, valve-train file,
        lift table), each with what it is, relative paths resolved as :meth:`problem` does;
        only the sidecars' existence is looked up."""
        base = Path(base_dir if base_dir is not None else self.base_dir or ".")
        d = self.problem_definition or {}
        files = [
            f for r in d.get("records", []) if "path" in r for f in record_files(base / r["path"])
        ]
        vt = d.get("valvetrain", {})
        if vt.get("file") not in (None, "default"):
            files.append((base / vt["file"], "valve-train file"))
        if vt.get("lift_table"):
            files.append((base / vt["lift_table"], "cam lift table"))
        return files

    def problem(self, base_dir: str | os.PathLike[str] | None = None) -> Problem:
        """Rebuild the fitted problem (with the noise used), e.g. to start MCMC from it.

        Relative paths are resolved against ``base_dir``, by default the directory of the
        JSON file the result was read from.
        """
        from valveid.identification.problem import Problem

        base = base_dir if base_dir is not None else self.base_dir
        return Problem.from_dict(self.problem_definition, Path(base) if base is not None else None)

    def to_pandas(self) -> pd.DataFrame:
        """Parameter table: value, stderr, relative stderr, bounds, unit and verdict."""
        import pandas as pd

        from valveid.io.record_checks import UNITS
        from valveid.parameters import REGISTRY

        rows = []
        for n in self.names:
            v, se = self.values[n], self.stderr[n]
            if n in REGISTRY:
                unit = REGISTRY[n].unit
            elif n.startswith("phase_"):
                unit = "deg"
            else:  # offset_<channel>_r<i>
                unit = UNITS.get(n[len("offset_") : n.rfind("_r")], "")
            rows.append(
                {
                    "name": n,
                    "value": v,
                    "stderr": se,
                    "rel_stderr": se / abs(v) if v != 0 else math.inf,
                    "lower": self.bounds[n][0],
                    "upper": self.bounds[n][1],
                    "unit": unit,
                    "verdict": self.identifiability.get(n, {}).get("verdict"),
                }
            )
        return pd.DataFrame(rows).set_index("name")


def _old_noise(sigma: dict[str, float]) -> dict[str, Any]:
    """The noise of a result written before per-record noise: one sigma per channel."""
    rows = [
        {"record": None, "channel": c, "n": None, "sigma": float(v), "given": False}
        for c, v in sigma.items()
    ]
    return {"kind": "white", "nu": None, "given": {}, "groups": rows}


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


@dataclass(frozen=True, eq=False)
class SamplingResult:
    """Outcome of :func:`run_until_converged` (and :func:`run_mcmc`).

    Attributes
    ----------
    names : tuple of str
        Parameter names, in chain column order.
    path : pathlib.Path
        The HDF5 checkpoint holding the chain (:mod:`valveid.identification.checkpoint`; read
        it with :meth:`valveid.identification.posterior.Posterior.load`).
    steps : int
        Steps in the chain (all sessions, when resumed).
    converged : bool
        Whether the stopping rule held at the last check
        (:func:`~valveid.identification.diagnostics.convergence`).
    message : str
        What happened, with the numbers behind ``converged`` and what to do if it is false.
    acceptance_fraction : float
        Mean acceptance fraction over walkers (about 0.2-0.5 is healthy).
    acceptance_per_walker : numpy.ndarray
        Acceptance fraction of each walker, shape ``(walkers,)`` (every ensemble's).
    ensembles : int
        Independent ensembles.
    tau : numpy.ndarray
        emcee's integrated autocorrelation time per parameter after burn-in, in steps.
    ess_bulk, ess_tail : numpy.ndarray
        Bulk and tail effective sample sizes after burn-in (Vehtari et al. 2021).
    rhat : numpy.ndarray
        Rank-normalised split R-hat across the ensembles after burn-in.
    mcse : dict of str to numpy.ndarray
        Monte Carlo standard error of each reported quantile (``q025`` ... ``q975``).
    burn_in : int
        Burn-in in steps (:func:`~valveid.identification.diagnostics.burn_in`).
    n_failures : int or None
        Failed forward solves during this call (from the target's ``failures`` counter);
        ``None`` when the target does not count them.
    n_evaluations : int
        Points at which this call evaluated the log posterior.
    wall_s : float
        Wall time of this call, in seconds.
    seed : int or None
        The seed that reproduces the chain when passed back as ``rng`` (``None`` when a
        :class:`numpy.random.Generator` was given).
    moves : str
        The proposal moves, a key of :data:`MOVES`.
    """

    names: tuple[str, ...]
    path: Path
    steps: int
    converged: bool
    message: str
    acceptance_fraction: float
    acceptance_per_walker: np.ndarray = field(repr=False)
    ensembles: int
    tau: np.ndarray
    ess_bulk: np.ndarray
    ess_tail: np.ndarray
    rhat: np.ndarray
    mcse: dict[str, np.ndarray] = field(repr=False)
    burn_in: int
    n_failures: int | None
    n_evaluations: int
    wall_s: float
    seed: int | None
    moves: str = defaults.MOVES

    @property
    def success(self) -> bool:
        """Same as :attr:`converged`."""
        return self.converged

    @property
    def walkers(self) -> int:
        """Walkers of each ensemble."""
        return int(self.acceptance_per_walker.size) // self.ensembles

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary of the result."""
        return {
            "names": list(self.names),
            "path": str(self.path),
            "steps": self.steps,
            "walkers": self.walkers,
            "ensembles": self.ensembles,
            "converged": self.converged,
            "message": self.message,
            "acceptance_fraction": self.acceptance_fraction,
            "tau": _floats(self.tau),
            "ess_bulk": _floats(self.ess_bulk),
            "ess_tail": _floats(self.ess_tail),
            "rhat": _floats(self.rhat),
            "mcse": {q: _floats(v) for q, v in self.mcse.items()},
            "burn_in": self.burn_in,
            "n_failures": self.n_failures,
            "n_evaluations": self.n_evaluations,
            "wall_s": self.wall_s,
            "seed": self.seed,
            "moves": self.moves,
        }

    def to_pandas(self) -> pd.DataFrame:
        """Per-parameter diagnostics: columns ``tau``, ``ess_bulk``, ``ess_tail``, ``rhat`` and
        ``mcse_<quantile>``, indexed by name."""
        import pandas as pd

        return pd.DataFrame(
            {
                "tau": self.tau,
                "ess_bulk": self.ess_bulk,
                "ess_tail": self.ess_tail,
                "rhat": self.rhat,
                **{f"mcse_{q}": v for q, v in self.mcse.items()},
            },
            index=pd.Index(list(self.names), name="parameter"),
        )


def _floats(a: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(a, dtype=float)]
