"""The user-facing package: what `import refdem` costs and exports."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _fresh_python(code: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True)
    return out.stdout


def test_import_refdem_does_not_import_scipy_or_matplotlib():
    # scipy.interpolate was 0.58 s of the 0.8 s of `import refdem` for one spline (ZetaTable),
    # scipy.special 0.20 s (zeta's Carlson integrals, the Beta function of the contact time)
    # and scipy.spatial 0.25 s (the neighbour list's and packing's cKDTree) of the 0.45 s
    # left: each is imported where it is used (python -X importtime: 0.45 -> 0.21 s
    # cumulative, on the shared 2-core machine at load 3); matplotlib is the figures' business.
    out = _fresh_python(
        "import sys, refdem\n"
        "refdem.simulate, refdem.saeki2005, refdem.DamperConfig\n"
        "heavy = sorted(m for m in sys.modules\n"
        "               if m.split('.')[0] == 'matplotlib' or m.split('.')[:2] in (\n"
        "                   ['scipy', 'interpolate'], ['scipy', 'special'], ['scipy', 'spatial'],\n"
        "                   ['scipy', 'sparse'], ['scipy', 'integrate'], ['scipy', 'optimize']))\n"
        "print(heavy)\n")
    assert out.strip() == "[]"


def test_the_lazily_imported_scipy_functions_give_the_same_numbers():
    """The contact-time integral from math.gamma is scipy's Beta function bit for bit, and
    zeta (scipy.special imported in the function) is the flat wall's sqrt(r/8) at R = inf."""
    from scipy.special import beta

    from refdem.model.contact import hertz, timestep
    # the same double here; one ulp allowed for another platform's libm
    assert abs(timestep.HERTZ_TIME_INTEGRAL - 0.4 * beta(0.4, 0.5)) <= np.spacing(1.4716375921623523)
    assert abs(hertz.zeta(0.002, float("inf")) - (0.002 / 8) ** 0.5) < 1e-15


def test_zeta_table_still_builds_its_spline():
    from refdem.model.contact import ZetaTable, cylinder_stiffness_factor

    table = ZetaTable(n=33)
    assert abs(table(0.004, 0.03) / cylinder_stiffness_factor(0.004, 0.03) - 1.0) < 1e-5


def test_import_refdem_imports_nothing_heavy_until_a_name_is_used():
    # the exports are imported on first use (PEP 562): `import refdem` alone imports no NumPy
    # (python -X importtime: 0.28 s -> 0.015 s cumulative on the 2-core machine); the first
    # look-up of an export imports its module, and only that one
    out = _fresh_python(
        "import sys, refdem\n"
        "print('numpy' in sys.modules, 'refdem.run.simulate' in sys.modules)\n"
        "refdem.saeki2005\n"
        "print('numpy' in sys.modules, 'refdem.run.simulate' in sys.modules)\n")
    assert out.split() == ["False", "False", "True", "False"]


def test_every_export_is_the_object_of_its_module():
    import importlib

    import refdem
    for name, module in refdem._EXPORTS.items():
        mod = importlib.import_module(module)
        expected = mod if name in refdem._MODULES else getattr(mod, name)
        assert getattr(refdem, name) is expected, name
        assert name in dir(refdem) and name in refdem.__all__
    assert refdem.simulate.__name__ == "simulate" and callable(refdem.sweep)
    from refdem import DamperConfig, saeki2005
    assert isinstance(saeki2005(), DamperConfig)
    with pytest.raises(AttributeError, match="no attribute 'simulator'"):
        refdem.simulator


def test_the_readme_lists_every_export_with_one_line():
    import re

    import refdem
    text = (ROOT / "README.md").read_text()
    section = text.split("## In Python", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `refdem\.(\w+)` \| (.+) \|$", section, flags=re.M)
    listed = [name for name, what in rows if what.strip()]
    assert sorted(listed) == sorted(n for n in refdem.__all__ if n != "__version__")
    assert len(listed) == len(set(listed))


def test_the_command_line_starts_without_scipy_integrate_or_matplotlib():
    # `refdem --help` imports every subcommand's module; the conformance kit's independent
    # implementation imported scipy.integrate and scipy.optimize at module level, 0.45 s of
    # the 1.0-1.2 s of `refdem --help` (now 0.3-0.4 s): they are imported where they are used
    out = _fresh_python(
        "import sys\nfrom refdem.cli.main import build_parser\nbuild_parser()\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'\n"
        "             or m.split('.')[:2] in (['scipy', 'integrate'], ['scipy', 'optimize'])))\n")
    assert out.strip() == "[]"


def test_saeki2005_names_what_it_takes_for_an_unknown_keyword():
    import refdem
    with pytest.raises(TypeError, match=r"^saeki2005\(\) got an unexpected keyword argument "
                                        r"'bogus': it takes n_cavities, .*duration"):
        refdem.saeki2005(bogus=1)
    assert refdem.saeki2005(duration=0.5, seed=3).numerics.seed == 3


def test_simulate_names_what_it_takes():
    """refdem.simulate(None) and simulate({}) raised AttributeError from deep inside."""
    import refdem
    for bad, name in ((None, "NoneType"), ({}, "dict"), ("saeki2005", "str")):
        with pytest.raises(TypeError, match=rf"^simulate\(\) expected a DamperConfig .*got {name}$"):
            refdem.simulate(bad)
    with pytest.raises(TypeError, match=r"^simulate_batch\(\) expected a list of DamperConfig.*"
                                        r"got a int in it"):
        refdem.simulate_batch([refdem.saeki2005(), 3])
    with pytest.raises(TypeError, match="got one DamperConfig"):
        refdem.simulate_batch(refdem.saeki2005())
