"""The mutation check of tools/mutations.py stays runnable: every mutation's line occurs
exactly once in today's source, and every test it names exists (tests/README.md)."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mutations():
    spec = importlib.util.spec_from_file_location("mutations", ROOT / "tools" / "mutations.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("mutations", module)  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module.MUTATIONS


MUTATIONS = _mutations()


def test_at_least_ten_mutations_across_the_stages():
    assert len(MUTATIONS) >= 10
    assert len({m.id for m in MUTATIONS}) == len(MUTATIONS)
    assert {m.stage for m in MUTATIONS} >= {"io", "kinematics", "dynamics", "identification"}


@pytest.mark.parametrize("mutation", MUTATIONS, ids=lambda m: m.id)
def test_mutation_applies_and_names_existing_tests(mutation):
    source = (ROOT / "src" / "valveid" / mutation.path).read_text()
    assert source.count(mutation.old) == 1, f"{mutation.id}: update tools/mutations.py"
    assert mutation.new != mutation.old
    for node in mutation.tests:
        path, _, name = node.partition("::")
        assert (ROOT / path).exists(), node
        if name:
            test_name = name.split("[")[0]
            text = (ROOT / path).read_text()
            assert re.search(rf"^def {re.escape(test_name)}\(", text, re.MULTILINE), node
