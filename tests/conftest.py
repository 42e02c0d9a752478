import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def _shared_dir(sub):
    d = SHARED / "data" / sub
    if not d.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"reference data {d} is missing under CI")
        pytest.skip(f"reference data {d} not found (expected ../shared beside the repository)")
    return d


@pytest.fixture(scope="session")
def libdai_dir():
    return _shared_dir("libdai")


@pytest.fixture(scope="session")
def uai_dir():
    return _shared_dir("uai2014")
