import os
import signal

import pytest
from hypothesis import HealthCheck, settings

# The interrupt tests send SIGINT to this process or to refdem commands it starts. A shell
# starts a background job (cmd &, nohup) with SIGINT ignored, which the children inherit and
# which refdem rightly leaves alone (refdem.run.checkpoint.DeferredInterrupts), so that those
# tests would fail for the way the suite was started: restore Python's default handler (the
# children then start with SIGINT at its default action).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Hypothesis profiles, chosen by the HYPOTHESIS_PROFILE environment variable (README, Tests):
# - default: 60 examples per property, which keeps the default suite within its budget;
# - ci: 300 examples, derandomized (the same examples on every run, so a CI failure is seen
#   again when the job is re-run), with the reproduction blob printed;
# - thorough: 2000 fresh random examples per property, for a search before a release.
# No deadline, and no health check on the speed of drawing examples: the machine is shared
# and a slow example or a slow draw is not a failure. (test_build_equals_brute_force failed
# once in the unmutated baseline of a mutation run on a loaded machine, its reason not
# recorded, now kept by python -m tests.maintenance.mutants; 6000 examples of it pass on a quiet one. A
# slow draw of the beds strategy is one cause that load alone can give.) The strategies
# (tests/strategies.py) draw physical contact states, so failures shrink to readable ones.
SHARED = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("default", max_examples=60, **SHARED)
settings.register_profile("ci", max_examples=300, derandomize=True, print_blob=True, **SHARED)
settings.register_profile("thorough", max_examples=2000, print_blob=True, **SHARED)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


#: Test files whose tests run longest (the notebooks, the precision study): collected
#: first, so that with pytest-xdist (-n auto) they start at once on one worker while the
#: other worker takes the many short tests, instead of ending the run alone.
LONG_FIRST = ("test_tutorials.py", "test_bench_precision.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FIRST)))   # stable sort


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """A packing cache shared by the tiny runs of one test module (each settles its beds once)."""
    return tmp_path_factory.mktemp("cache")


@pytest.fixture
def cache(cache_dir, monkeypatch):
    """$REFDEM_CACHE set to the module's :func:`cache_dir` (modules may define their own)."""
    monkeypatch.setenv("REFDEM_CACHE", str(cache_dir))
    return cache_dir
