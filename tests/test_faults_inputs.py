"""Bad inputs as a user gives them, through the command line: each is refused before anything
runs, in one line on stderr naming what is wrong, with exit status 2; never a traceback,
never a silent acceptance, never a hang. (The model-level checks behind these lines are in
tests/test_strict_inputs.py; faults of files and processes in tests/test_faults_*.py.)"""

import json

import pytest

from refdem.cli.main import main
from refdem.model.presets import saeki2005

#: (argv, a piece of the message). Every case must exit 2 with one line.
CASES = [
    (["run", "--set", "excitation.frequency=true"], "Excitation.frequency = True is not allowed"),
    (["run", "--set", "excitation.frequency=[1,2]"], "not a list or array"),
    (["run", "--set", "excitation.frequency=null"], "Excitation.frequency"),
    (["run", "--set", "numerics.seed=1.5"], "must be an integer"),
    (["run", "--set", "numerics.model=bogus"], "must be one of"),
    (["run", "--set", "foo.bar=1"], "no section 'foo'"),
    (["run", "--set", "excitation.frequency"], "expected SECTION.FIELD=VALUE"),
    (["run", "--duration", "nan"], "Numerics.duration = nan"),
    (["run", "--duration", "1e-9"], "Numerics.duration = 1e-09 is out of range"),
    (["run", "--duration", "1e9"], "more than the 1e+10"),
    (["run", "--dt", "1e-4"], "stability limit"),
    (["run", "--set", "contacts.particle_particle.stiffness=1e300"], "absurdly small"),
    (["run", "--set", "contacts.particle_particle.alpha=1000"], "ContactParams.alpha = 1000.0"),
    (["run", "--cavities", "0"], "Cavities.count = 0"),
    (["run", "--cavities", "1.5"], "invalid int value"),
    (["run", "--per-cavity", "100000"], "do not fit under the lid"),
    (["run", "--checkpoint-every", "nan"], "--checkpoint-every nan"),
    (["run", "--plot-periods", "0"], "--plot-periods 0"),
    (["run", "--backend", "bogus"], "--backend bogus"),
    (["run", "--config", "{missing}"], "No such file"),
    (["run", "--config", "{bad_json}"], "corrupt or truncated JSON"),
    (["run", "--config", "{truncated_npz}"], "truncated or corrupt"),
    (["run", "--config", "{no_numerics}"], "missing section 'numerics'"),
    (["run", "--config", "{version_99}"], "unknown key 'version'"),
    (["run", "--config", "{format_99}"], "written by a newer refdem"),
    (["run", "--config", "{string_dt}"], "Numerics.dt = '1e-5' is not allowed"),
    (["run", "--out", "{a_file}"], "is a file, not a directory"),
    (["run", "--dump-config", "{a_dir}"], "is a directory"),
    (["sweep", "--max-batch", "0"], "--max-batch"),
    (["sweep", "--workers", "0"], "--workers 0"),
    (["sweep", "--frequency-range", "7", "9", "1e-12"], "frequencies"),
    (["sweep", "--frequency-range", "nan", "9", "0.1"], "--frequency-range"),
    (["sweep", "--vary", "seed=0,1", "--vary", "numerics.seed=2"], "both sweep numerics.seed"),
    (["sweep", "--vary", "seed=a,b"], "Numerics.seed = 'a'"),
    (["sweep", "--vary", "excitation.frequency=true"], "Excitation.frequency = True"),
    (["sweep", "--out", "{a_file}"], "is a file, not a directory"),
    (["figure", "fig7", "--quick", "--out", "{a_file}"], "is a file, not a directory"),
    (["export-lammps", "--out", "{a_file}"], "is a file, not a directory"),
    (["conformance", "--output", "{a_dir}"], "is a directory"),
    (["bench", "--output", "{a_dir}"], "is a directory"),
    (["table", "--speeds", "nan"], "v = nan"),
    (["run", "--dump-config", ""], "--dump-config ''"),
    (["run", "--out", ""], "argument --out: '' is not a directory name"),
    (["sweep", "--out", ""], "argument --out: '' is not a directory name"),
    (["run", "--frequency", "1e5", "--amplitude", "1e-6"], "sampled too coarsely"),
    (["run", "--amplitude", "1e300"], "peak acceleration"),
    (["run", "--frequency", "1e308"], "peak acceleration"),
    (["run", "--set", "numerics.gravity=1e9"], "Numerics.gravity = 1000000000.0"),
    (["run", "--config", "{duplicate_key}"], "'frequency' is given twice"),
    (["run", "--config", "{deep_json}"], "nested too deeply"),
    (["sweep", "--frequencies", "8", "8"], "given twice"),
    (["sweep", "--vary", "seed=0,0"], "given twice"),
    (["figure", "fig2", "--out", "{figure_dir}"], "is a directory"),
    (["conformance", "--regenerate", "--golden", "{under_a_file}"], "Not a directory"),
]


@pytest.fixture
def files(tmp_path):
    cfg = saeki2005().to_dict()
    paths = {"missing": tmp_path / "missing.json", "a_file": tmp_path / "a_file",
             "a_dir": tmp_path / "a_dir", "bad_json": tmp_path / "bad.json",
             "truncated_npz": tmp_path / "t.npz", "no_numerics": tmp_path / "nonum.json",
             "version_99": tmp_path / "v99.json", "format_99": tmp_path / "f99.json",
             "string_dt": tmp_path / "str.json"}
    paths["a_file"].write_text("x")
    paths["duplicate_key"] = tmp_path / "dup.json"
    paths["duplicate_key"].write_text(json.dumps(cfg).replace(
        '"frequency": 8.3', '"frequency": 8.3, "frequency": 1000000.0'))
    paths["deep_json"] = tmp_path / "deep.json"
    paths["deep_json"].write_text("[" * 100_000)
    paths["figure_dir"] = tmp_path / "figs"
    (paths["figure_dir"] / "fig2" / "fig2.png").mkdir(parents=True)   # a directory in its place
    paths["under_a_file"] = paths["a_file"] / "golden"
    paths["a_dir"].mkdir()
    paths["bad_json"].write_text('{"primary": ')
    paths["truncated_npz"].write_bytes(b"PK\x03\x04" + b"\0" * 50)
    paths["no_numerics"].write_text(json.dumps({k: v for k, v in cfg.items() if k != "numerics"}))
    paths["version_99"].write_text(json.dumps({**cfg, "version": 99}))
    paths["format_99"].write_text(json.dumps({"format": "refdem-config-99", **cfg}))
    paths["string_dt"].write_text(json.dumps({**cfg, "numerics": {**cfg["numerics"], "dt": "1e-5"}}))
    return paths


@pytest.mark.parametrize("argv,message", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_a_bad_input_is_one_line_and_exit_2(argv, message, files, tmp_path, capsys, monkeypatch):
    import refdem.run.simulate as sim

    def never(*a, **k):
        raise AssertionError("a bad input reached the simulation")
    monkeypatch.setattr(sim, "simulate_batch", never)
    monkeypatch.chdir(tmp_path)                   # default output directories land here
    argv = [a.format(**{k: str(v) for k, v in files.items()}) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "error" in lines[0] and message in lines[0], err
    assert "Traceback" not in err


def test_a_result_file_whose_series_disagree_is_refused(tmp_path):
    import numpy as np

    from refdem.run.results import ResultFileError, SimulationResult
    t = np.linspace(0.0, 1.0, 11)
    res = SimulationResult(config=saeki2005(), t=t, x=np.zeros(3), u=np.zeros(11),
                           primary_force=np.zeros(11), energy=np.zeros(11),
                           energy_residual=np.zeros(11))
    path = res.save(tmp_path / "r.npz")
    with pytest.raises(ResultFileError, match=r"x has shape \(3,\), t has \(11,\)"):
        SimulationResult.load(path)


def test_a_cache_entry_that_is_a_directory_warns_and_the_run_goes_on(tmp_path):
    import numpy as np

    from refdem.run import packing
    (tmp_path / "entry.npz").mkdir()
    packing._WARNED_DIRS.discard(str(tmp_path))      # this directory not yet warned about
    with pytest.warns(RuntimeWarning, match="cannot be written"):
        packing._save_cached(tmp_path / "entry.npz", np.zeros((2, 3)))
