"""Property-based fuzz of the two artefacts: ``fit.json`` and ``posterior.h5`` (hypothesis).

The published example's fit result and (the first steps of) its posterior are mutated the way
a hand edit, a script or a damaged disk mutates them: a value anywhere in the document replaced
by any JSON value, a key deleted or added; an HDF5 attribute given another type or value, a
dataset replaced by one of another type or shape, an object deleted, a soft or external link
put in. The property: reading either refuses the file with a
:class:`~valveid.errors.ValveidError` that names it, or gives a result whose documented
invariants hold (and whose JSON is standard JSON). Never another exception.

Runs are derandomised; ``COUNTS`` (printed by the last test, ``pytest -s``) says how many
examples were tried, refused cleanly, and read.
"""

from __future__ import annotations

import collections
import json
import math
import shutil
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from valveid.errors import ValveidError
from valveid.identification.posterior import Posterior
from valveid.identification.results import FitResult
from valveid.io.json_file import dumps

COUNTS: collections.Counter = collections.Counter()

FUZZ = settings(
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=8,
)


def _strict(text: str) -> Any:
    def refuse(name: str):
        raise ValueError(name)

    return json.loads(text, parse_constant=refuse)


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path in a JSON document (objects and arrays), the root excluded."""
    out = []
    items = (
        doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    )
    for key, value in items:
        out.append((*prefix, key))
        if len(out) < 400:
            out.extend(_paths(value, (*prefix, key)))
    return out


def _refused(exc: BaseException, path: Path, what: str) -> None:
    assert isinstance(exc, ValveidError), f"{what}: {type(exc).__name__}: {exc}"
    message = str(exc)
    assert "\n" not in message.strip() or len(message) < 2000
    COUNTS[f"{what}: clean error"] += 1


@pytest.fixture(scope="module")
def fit_doc(workspace: Path) -> dict:
    return json.loads((workspace / "fit.json").read_text())


@settings(FUZZ, max_examples=100)
@given(data=st.data())
def test_a_mutated_fit_result_is_read_or_refused(workspace, tmp_path_factory, fit_doc, data):
    doc = json.loads(json.dumps(fit_doc))
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        paths = _paths(doc)
        where = data.draw(st.sampled_from(paths), label="path")
        parent = doc
        for key in where[:-1]:
            parent = parent[key]
        action = data.draw(st.sampled_from(["replace", "delete", "add"]), label="action")
        if action == "replace":
            parent[where[-1]] = data.draw(JSON_VALUES, label="value")
        elif action == "delete":
            del parent[where[-1]]
        elif isinstance(parent, dict):
            parent[data.draw(st.text(max_size=6), label="key")] = data.draw(JSON_VALUES)
        else:
            parent.append(data.draw(JSON_VALUES))
    path = workspace / "fuzzed_fit.json"
    path.write_text(json.dumps(doc))
    COUNTS["fit.json: tried"] += 1
    try:
        fit = FitResult.from_json(path)
        fit.to_pandas()
        fit.input_files()
        problem = fit.problem() if fit.problem_definition else None
    except Exception as exc:  # noqa: BLE001  (the property: only ValveidError)
        _refused(exc, path, "fit.json")
        return
    COUNTS["fit.json: read"] += 1
    assert fit.names == list(doc["parameters"])
    for name in fit.names:
        lower, upper = fit.bounds[name]
        assert lower <= upper and math.isfinite(fit.values[name])
    _strict(dumps(fit.to_dict()))
    if problem is not None:
        assert set(problem.names) <= set(fit.names)


@pytest.fixture(scope="module")
def small_posterior(workspace: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The published chain's first 60 steps, with its header: a posterior quick to copy."""
    out = tmp_path_factory.mktemp("fuzz_posterior") / "small.h5"
    with h5py.File(workspace / "posterior.h5", "r") as src, h5py.File(out, "w") as dst:
        for group in ("mcmc", "valveid"):
            g = dst.create_group(group)
            for key, value in src[group].attrs.items():
                g.attrs[key] = value
            for key, obj in src[group].items():
                data = obj[:60] if key in ("chain", "log_prob") else obj[()]
                g.create_dataset(key, data=data, dtype=obj.dtype)
        dst["mcmc"].attrs["iteration"] = 60
    for record in (workspace / "records").iterdir():
        target = out.parent / "records" / record.name
        target.parent.mkdir(exist_ok=True)
        shutil.copyfile(record, target)
    return out


ATTRIBUTE_VALUES = (
    st.integers(-(2**40), 2**40)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
    | st.binary(max_size=12)
    | st.sampled_from(['["alpha"]', "[]", '["a", "a"]', "5", "null", "{}", '["log"]'])
    | st.lists(st.integers(-3, 3), min_size=1, max_size=4).map(np.array)
)

DATASET_VALUES = st.one_of(
    st.tuples(
        st.sampled_from(["f8", "i4", "S3", "f4"]),
        st.lists(st.integers(0, 70), min_size=0, max_size=3),
    ),
)


@settings(FUZZ, max_examples=40)
@given(data=st.data())
def test_a_mutated_posterior_is_read_or_refused(small_posterior, tmp_path_factory, data):
    path = small_posterior.parent / "fuzzed.h5"
    shutil.copyfile(small_posterior, path)
    with h5py.File(path, "a") as f:
        for _ in range(data.draw(st.integers(1, 2), label="mutations")):
            group = f[data.draw(st.sampled_from(["mcmc", "valveid"]), label="group")]
            action = data.draw(
                st.sampled_from(["attribute", "dataset", "delete", "soft link", "external link"]),
                label="action",
            )
            attrs, items = sorted(group.attrs), sorted(group)
            if action == "attribute" and attrs:
                key = data.draw(st.sampled_from(attrs), label="attribute")
                group.attrs[key] = data.draw(ATTRIBUTE_VALUES, label="value")
            elif action == "dataset" and items:
                key = data.draw(st.sampled_from(items), label="dataset")
                dtype, shape = data.draw(DATASET_VALUES, label="dtype, shape")
                del group[key]
                group.create_dataset(key, data=np.zeros(shape, dtype=dtype))
            elif action == "delete" and (attrs or items):
                key = data.draw(st.sampled_from(attrs + items), label="deleted")
                if key in group.attrs:
                    del group.attrs[key]
                else:
                    del group[key]
            elif action == "soft link":
                target = data.draw(st.sampled_from(["/mcmc/chain", "/valveid/loop", "/nowhere"]))
                name = "loop" if target.endswith("loop") else "soft"
                if group.get(name, getlink=True) is None:  # `in` follows (dangling) links
                    group[name] = h5py.SoftLink(target)
            elif group.get("ext", getlink=True) is None:
                group["ext"] = h5py.ExternalLink("/etc/hostname", "/x")
    COUNTS["posterior.h5: tried"] += 1
    try:
        post = Posterior.load(path)
        summary = post.to_dict()
        text = dumps(summary)
        if post.definition is not None:
            post.fit_result()
            post.input_files()
    except Exception as exc:  # noqa: BLE001  (the property: only ValveidError)
        _refused(exc, path, "posterior.h5")
        return
    COUNTS["posterior.h5: read"] += 1
    _strict(text)
    assert len(set(post.names)) == len(post.names) == post.samples.shape[1]
    assert np.all(np.isfinite(post.samples))


def test_counts(capsys):
    """The tally of the fuzzed artefacts (``pytest -s`` shows it)."""
    with capsys.disabled():
        print(f"\nartefact fuzz: {dict(COUNTS)}")
    for what in ("fit.json", "posterior.h5"):
        tried = COUNTS[f"{what}: tried"]
        assert tried >= 40  # the CI budget of the slower posterior fuzz
        assert tried == COUNTS[f"{what}: clean error"] + COUNTS[f"{what}: read"]
