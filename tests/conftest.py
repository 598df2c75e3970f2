"""Shared test settings: hypothesis profile (no deadline: machines are noisy)."""

import os
import pathlib

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "smorl", deadline=None, max_examples=25, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "smorl"))


# ---------------------------------------------------------------- the two tiers

#: the second tier (``make test-all``): node ids listed in tests/tier2.txt
_TIER2_FILE = pathlib.Path(__file__).with_name("tier2.txt")


def _tier2_ids() -> set[str]:
    lines = _TIER2_FILE.read_text().splitlines()
    return {ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith("#")}


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config, items):
    """Mark the tests listed in tests/tier2.txt ``tier2`` (``make test`` deselects them)."""
    tier2 = _tier2_ids()
    seen = set()
    for item in items:
        base = item.nodeid.split("[", 1)[0]
        if base in tier2:
            item.add_marker(pytest.mark.tier2)
            seen.add(base)
    missing = tier2 - seen
    # a stale line (a renamed or removed test) is an error, but only when the whole suite
    # was collected (a run of one file collects only part of it)
    if missing and not config.args_source == pytest.Config.ArgsSource.ARGS:
        raise pytest.UsageError(f"tests/tier2.txt names tests that do not exist: "
                                f"{sorted(missing)}")
