"""Shared fixtures: the default valve train is built once per test session."""

from __future__ import annotations

import pytest

from valveid.valvetrain import Valvetrain


@pytest.fixture(scope="session")
def default_vt() -> Valvetrain:
    """``Valvetrain.default()`` with its forward model (kinematics on the dynamics grid) built."""
    vt = Valvetrain.default()
    vt.forward_model  # noqa: B018  (build the cached kinematics and parameters once)
    return vt


@pytest.fixture(scope="session")
def hydraulic_vt() -> Valvetrain:
    """The default valve train with the hydraulic lash adjuster (``hla = "hydraulic"``)."""
    vt = Valvetrain.default().with_hla("hydraulic")
    vt.forward_model  # noqa: B018
    return vt
