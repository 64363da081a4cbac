"""Fixtures for the deploy/ tests."""

from __future__ import annotations

import shutil

import pytest
from deploy_support import Pki, make_pki


@pytest.fixture(scope="session")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    """A fleet CA, leaf certificates for router, manager, monitor, robot z250-01 and the bases of
    z250-01 and z250-02, and a stranger."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed: cannot make test certificates")
    return make_pki(tmp_path_factory.mktemp("pki"))
