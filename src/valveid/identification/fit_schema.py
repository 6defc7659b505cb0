"""The layout of a fit result (``fit.json``, format ``valveid-fit/1``), checked on reading.

:func:`check_fit_document` runs before anything in the document is used, so a hand-edited or
crafted file is refused with the file and the key at fault (``fit.json: noise_sigma: expected an
object, got an array``), never a traceback. It checks the types of every key that
:meth:`valveid.identification.results.FitResult.from_dict` and :meth:`Problem.from_dict
<valveid.identification.problem.Problem.from_dict>` read, and across keys: every free and
every named parameter of the problem has an entry in ``parameters``, the correlation matrix is
square in their number, bounds are ordered. The same checks serve the copy of the fit result
stored in a posterior (its ``definition``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from valveid.dynamics.simulate import SolverSettings
from valveid.io.schema import (
    Where,
    boolean,
    integer,
    mapping,
    names,
    number,
    number_list,
    sequence,
    text,
)

__all__ = ["check_fit_document", "check_problem_definition"]

_SETTINGS = tuple(f.name for f in dataclasses.fields(SolverSettings))
#: The keys of a fit result that must be there (the others have defaults).
_FIT_KEYS = (
    "parameters",
    "correlation",
    "fisher_eigenvalues",
    "condition_number",
    "aic",
    "bic",
    "record_rms",
    "identifiability",
    "success",
    "message",
)


def _bounds(where: Where, value: Any) -> None:
    pair = sequence(where, value, length=2)
    lower, upper = (number(where.at(i), v, finite=False) for i, v in enumerate(pair))
    if not lower <= upper:
        raise where.fail(f"expected [lower, upper] with lower <= upper, got [{lower}, {upper}]")


def _require(where: Where, d: Mapping[str, Any], keys: tuple[str, ...]) -> None:
    """Every one of ``keys`` is present (its type is checked by the caller)."""
    for key in keys:
        if key not in d:
            raise where.fail(f"missing key {key!r}")


def _optional(d: Mapping[str, Any], key: str, check: Any, where: Where, **kw: Any) -> None:
    if key in d:
        check(where.at(key), d[key], **kw)


def _sigmas(where: Where, value: Any) -> None:
    for c, v in mapping(where, value).items():
        number(where.at(c), v, positive=True)


def check_noise(where: Where, value: Any) -> None:
    """A noise model (:meth:`NoiseModel.to_dict
    <valveid.identification.likelihood.NoiseModel.to_dict>`: ``kind``, ``nu``, ``given``
    sigmas by channel, one row per record and channel in ``groups``), or the layout before
    per-record noise (``sigma`` by channel, ``given`` channels)."""
    noise = mapping(where, value)
    if "groups" not in noise:  # one sigma per channel
        _require(where, noise, ("sigma",))
        _sigmas(where.at("sigma"), noise["sigma"])
        for c in names(where.at("given"), noise.get("given", [])):
            if c not in noise["sigma"]:
                raise where.at("given").fail(f"{c!r} has no sigma entry")
        return
    _optional(noise, "kind", text, where)
    _optional(noise, "nu", number, where, nullable=True)
    _sigmas(where.at("given"), noise.get("given", {}))
    for i, row in enumerate(sequence(where.at("groups"), noise["groups"])):
        w = where.at("groups").at(i)
        r = mapping(w, row)
        _require(w, r, ("record", "channel", "sigma"))
        integer(w.at("record"), r["record"], nullable=True)
        text(w.at("channel"), r["channel"])
        number(w.at("sigma"), r["sigma"], positive=True)
        _optional(r, "n", integer, w, nullable=True)
        _optional(r, "given", boolean, w)


def check_problem_definition(where: Where, problem: Any, parameters: Mapping[str, Any]) -> None:
    """The ``problem`` of a fit result (:meth:`Problem.to_dict
    <valveid.identification.problem.Problem.to_dict>`): records, valve train, free and named
    parameters (each with an entry in ``parameters``), bounds, noise and solver settings."""
    d = mapping(where, problem)
    if not d:
        return
    _require(where, d, ("records", "valvetrain", "free", "noise"))
    records = sequence(where.at("records"), d.get("records"))
    if not records:
        raise where.at("records").fail("expected at least one record, got an empty array")
    for i, item in enumerate(records):
        w = where.at("records").at(i)
        entry = mapping(w, item)
        if "path" in entry:
            text(w.at("path"), entry["path"])
            if "sha256" in entry:
                digest = text(w.at("sha256"), entry["sha256"])
                if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
                    raise w.at("sha256").fail("expected 64 lower-case hex digits")
        elif "inline" in entry:
            inline = mapping(w.at("inline"), entry["inline"])
            number(w.at("inline").at("cam_rpm"), inline.get("cam_rpm"), positive=True)
            number_list(w.at("inline").at("cam_angle_deg"), inline.get("cam_angle_deg"))
            for c, v in mapping(w.at("inline").at("channels"), inline.get("channels")).items():
                number_list(w.at("inline").at("channels").at(c), v)
        else:
            raise w.fail("expected an object with 'path' (a record file) or 'inline'")
    vt = mapping(where.at("valvetrain"), d.get("valvetrain"))
    _require(where.at("valvetrain"), vt, ("file",))
    text(where.at("valvetrain").at("file"), vt.get("file"))
    if vt.get("lift_table") is not None:
        text(where.at("valvetrain").at("lift_table"), vt["lift_table"])
    _optional(vt, "changes", mapping, where.at("valvetrain"))
    known = set(parameters)
    free = names(where.at("free"), d.get("free"))
    listed = names(where.at("names"), d["names"]) if "names" in d else free
    for key, group in (("free", free), ("names", listed)):
        for name in group:
            if name not in known:
                raise where.at(key).fail(
                    f"{name!r} has no entry in 'parameters' (which has {', '.join(parameters)})"
                )
    for key in ("bounds", "priors", "scales", "fixed", "nuisance"):
        _optional(d, key, mapping, where)
    for name, pair in d.get("bounds", {}).items():
        _bounds(where.at("bounds").at(name), pair)
    for name, value in d.get("fixed", {}).items():
        number(where.at("fixed").at(name), value, finite=True)
    check_noise(where.at("noise"), d.get("noise"))
    _optional(d, "discrepancy", mapping, where)
    settings = mapping(where.at("settings"), d.get("settings", {}))
    for key, value in settings.items():
        if key not in _SETTINGS:
            raise where.at("settings").fail(f"unknown key {key!r}; valid: {', '.join(_SETTINGS)}")
        number(where.at("settings").at(key), value, positive=True)


def check_fit_document(where: Where, d: Any) -> None:
    """Every key of a fit result that is read, with its type and the checks across keys.

    Parameters
    ----------
    where : valveid.io.schema.Where
        The file (and, for the copy inside a posterior, the key) named in errors.
    d : object
        The parsed JSON document.

    Raises
    ------
    InputFileError
        Naming the file and the key at fault.
    """
    doc = mapping(where, d)
    _require(where, doc, _FIT_KEYS)
    params = mapping(where.at("parameters"), doc.get("parameters"))
    if not params:
        raise where.at("parameters").fail("expected at least one parameter, got none")
    for name, entry in params.items():
        w = where.at("parameters").at(name)
        e = mapping(w, entry)
        _require(w, e, ("value", "stderr", "bounds"))
        number(w.at("value"), e.get("value"), finite=True)
        number(w.at("stderr"), e.get("stderr"), nullable=True)
        _bounds(w.at("bounds"), e.get("bounds"))
    n = len(params)
    rows = sequence(where.at("correlation"), doc.get("correlation"), length=n)
    for i, row in enumerate(rows):
        sequence(where.at("correlation").at(i), row, length=n)
        number_list(where.at("correlation").at(i), row)
    number_list(where.at("fisher_eigenvalues"), doc.get("fisher_eigenvalues"))
    for key in ("condition_number", "aic", "bic"):
        number(where.at(key), doc.get(key), nullable=True)
    _optional(doc, "chi_square", number, where, nullable=True)
    if "noise" in doc:
        check_noise(where.at("noise"), doc["noise"])
    elif "noise_sigma" in doc:  # results before per-record noise: one sigma per channel
        _sigmas(where.at("noise_sigma"), doc["noise_sigma"])
    else:
        raise where.fail("missing key 'noise'")
    for i, item in enumerate(sequence(where.at("record_rms"), doc.get("record_rms"))):
        mapping(where.at("record_rms").at(i), item)
    for name, entry in mapping(where.at("identifiability"), doc.get("identifiability")).items():
        mapping(where.at("identifiability").at(name), entry)
    boolean(where.at("success"), doc.get("success"))
    text(where.at("message"), doc.get("message"))
    for key in ("ndata", "n_evaluations", "n_failures"):
        _optional(doc, key, integer, where)
    _optional(doc, "seed", integer, where, minimum=None, nullable=True)
    _optional(doc, "version", text, where)
    for key in ("fisher_weakest_direction", "assessment"):
        _optional(doc, key, mapping, where)
    for i, item in enumerate(sequence(where.at("starts"), doc.get("starts", []))):
        mapping(where.at("starts").at(i), item)
    if "problem" in doc:
        check_problem_definition(where.at("problem"), doc["problem"], params)
