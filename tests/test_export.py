"""mavctl export: the package (controller.json, C API, Makefile, main.c), the strict C build of
every bundled vehicle's linear laws, the law hash, and bad input."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from mavctl import __version__
from mavctl.controllers import Controller, design
from mavctl.controllers.spec import load_spec
from mavctl.errors import ExportError
from mavctl.export import CSources, controller_hash, export_controller, law_hash
from mavctl.signals import STATES

from conftest import SPECIES

STRICT = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-c"]
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


@pytest.fixture(scope="module")
def lqr(plants):
    return design(plants("fruit_fly"), "lqr")


@pytest.fixture(scope="module")
def package(lqr, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "lqr"
    result = export_controller(lqr, out)
    return result, json.loads((out / "controller.json").read_text())


def test_controller_json_has_what_runs_the_law(lqr, package):
    result, data = package
    plant = lqr.plant
    assert [s["name"] for s in data["states"]] == list(STATES)
    assert {s["name"]: s["unit"] for s in data["states"]}["q"] == "rad/s"
    assert [i["name"] for i in data["inputs"]] == list(plant.inputs)
    for entry, lo, hi in zip(data["inputs"], plant.limits.lower, plant.limits.upper):
        assert (entry["min"], entry["max"]) == (lo, hi) and entry["unit"]
    np.testing.assert_array_equal(np.array(data["law"]["K"]), lqr.K)   # JSON round trip is exact
    assert data["law"]["integral_action"] and data["law"]["integrated_states"] == ["x", "y", "z"]
    assert "conditional integration" in data["law"]["anti_windup"]
    assert data["trim"]["value"] == plant.trim.value
    assert data["sample_time"] == lqr.sample_time and data["dt"] == lqr.dt
    assert data["scaling"]["state_scales"][0] == plant.vehicle.mean_flapping_speed
    assert data["mavctl_version"] == __version__
    assert data["spec_hash"] == result.spec_hash == controller_hash(lqr)
    for role, path in (("spec", lqr.spec.path), ("vehicle", plant.vehicle.path)):
        assert data["input_files"][role]["sha256"] == hashlib.sha256(open(path, "rb").read()).hexdigest()


def test_package_files_and_header_api(package):
    result, data = package
    d = result.directory
    assert set(result.files) == {"controller.json", "mavctl_controller.h", "mavctl_controller.c", "mavctl_hash.c",
                                 "mavctl_spec_hash.h", "export_error.h", "Makefile", "main.c"}
    header = (d / "mavctl_controller.h").read_text()
    assert "#define MAVCTL_NX 12" in header and "#define MAVCTL_NU 4" in header
    assert "typedef double mavctl_real;" in header
    for signature in ("int mavctl_init(void);", "void mavctl_reset(void);", "const char *mavctl_spec_hash(void);",
                      "int mavctl_step(const mavctl_real state[MAVCTL_NX], const mavctl_real reference[MAVCTL_NX],"):
        assert signature in header
    source = (d / "mavctl_controller.c").read_text()
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", source)   # static storage only
    assert set(re.findall(r"#include <(\w+)\.h>", source)) <= {"math", "stddef"}   # libm only
    assert f'#define MAVCTL_SPEC_HASH "{data["spec_hash"]}"' in (d / "mavctl_spec_hash.h").read_text()


@needs_gcc
@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_makefile_builds_and_the_example_runs(package, tmp_path):
    d = tmp_path / "pkg"
    shutil.copytree(package[0].directory, d)
    done = subprocess.run(["make", "-C", str(d)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "-Werror" in done.stdout
    run = subprocess.run([str(d / "mavctl_example")], capture_output=True, text=True)
    assert run.returncode == 0
    assert f"spec {package[1]['spec_hash']}, status 0" in run.stdout
    assert (d / "libmavctl_controller.a").is_file()


@needs_gcc
@pytest.mark.parametrize("precision", ["double", "single"])
@pytest.mark.parametrize("spec", ["lqr", "pole_placement"])
@pytest.mark.parametrize("species", SPECIES)
def test_exported_c_builds_with_strict_flags(plants, species, spec, precision, tmp_path):
    controller = design(plants(species), spec)
    result = export_controller(controller, tmp_path / "pkg", precision=precision)
    header = (result.directory / "mavctl_controller.h").read_text()
    assert f"typedef {'double' if precision == 'double' else 'float'} mavctl_real;" in header
    for source in ("mavctl_controller.c", "mavctl_hash.c", "main.c"):
        done = subprocess.run(STRICT + [source, "-o", str(tmp_path / f"{source}.o")], cwd=result.directory,
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr


def test_single_precision_has_no_double_arithmetic(lqr, tmp_path):
    export_controller(lqr, tmp_path / "f", precision="single")
    source = (tmp_path / "f" / "mavctl_controller.c").read_text()
    code = re.sub(r"/\*.*?\*/", "", source, flags=re.S)
    constants = re.findall(r"[-+]?\d+\.\d*(?:e[-+]?\d+)?f?|\d+e[-+]?\d+f?", code)
    assert constants and all(c.endswith("f") for c in constants if "." in c or "e" in c)
    assert "#define LAW_COS cosf" in source and "cos(" not in code


def test_json_format_writes_controller_json_only(lqr, tmp_path):
    result = export_controller(lqr, tmp_path / "j", fmt="json")
    assert result.files == ("controller.json",)
    assert sorted(p.name for p in (tmp_path / "j").iterdir()) == ["controller.json"]
    assert "build" not in json.loads((tmp_path / "j" / "controller.json").read_text())


def test_law_hash_changes_with_each_input():
    base = law_hash(b"spec", b"vehicle", "1.0")
    assert len(base) == 64 and base == law_hash(b"spec", b"vehicle", "1.0")
    for other in (law_hash(b"spec2", b"vehicle", "1.0"), law_hash(b"spec", b"vehicle2", "1.0"),
                  law_hash(b"spec", b"vehicle", "1.1"), law_hash(b"specv", b"ehicle", "1.0"),
                  law_hash(b"spec", b"vehicle", "1.0", b"x")):
        assert other != base


def test_controller_hash_sees_spec_vehicle_and_gain_changes(plants, lqr, tmp_path):
    base = controller_hash(lqr)
    changed_spec = design(plants("fruit_fly"), dataclasses.replace(load_spec("lqr"), integral_action=False))
    assert controller_hash(changed_spec) != base                    # in-memory change of the spec
    text = open(lqr.spec.path).read().replace("velocity = 0.1", "velocity = 0.11")
    assert text != open(lqr.spec.path).read()
    (tmp_path / "lqr.toml").write_text(text)
    assert controller_hash(design(plants("fruit_fly"), str(tmp_path / "lqr.toml"))) != base   # the file's bytes
    assert controller_hash(design(plants("hawkmoth"), "lqr")) != base
    plant = plants("fruit_fly")
    a = Controller.from_gain(plant, lqr.K[:, :12], dt=plant.dt)
    b = Controller.from_gain(plant, lqr.K[:, :12] * (1 + 1e-12), dt=plant.dt)
    assert controller_hash(a) != controller_hash(b)


def test_unknown_kind_and_missing_generator_are_one_error_and_write_nothing(plants, lqr, tmp_path):
    weird = Controller(lqr.design, kind="bang_bang")
    with pytest.raises(ExportError, match="kind 'bang_bang' cannot be exported"):
        export_controller(weird, tmp_path / "w")
    assert not (tmp_path / "w").exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(ExportError, match="format 'f' is not known"):
        export_controller(lqr, tmp_path / "w", fmt="f")
    with pytest.raises(ExportError, match="precision 'half' is not known"):
        export_controller(lqr, tmp_path / "w", precision="half")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="exists and is not a directory"):
        export_controller(lqr, tmp_path / "file")
    with pytest.raises(ExportError, match="does not exist"):
        export_controller(lqr, tmp_path / "no" / "such")


def test_mpc_dispatch_goes_to_export_mpc(plants, monkeypatch):
    import sys
    import types

    from mavctl import export

    calls = []
    own = "const char *mavctl_spec_hash(void)\n{\n    return MAVCTL_SPEC_HASH;\n}\n"
    module = types.ModuleType("mavctl.export_mpc")
    module.mpc_sources = lambda c, precision: calls.append(precision) or CSources({"mavctl_mpc.c": law},
                                                                                    ("mavctl_mpc.c",), ())
    monkeypatch.setitem(sys.modules, "mavctl.export_mpc", module)
    fake = Controller(design(plants("fruit_fly"), "lqr").design, kind="mpc")
    for law, hash_file in (("", True), (own, False)):        # mavctl_hash.c unless the law defines the function
        sources = export.c_sources(fake, "single")
        assert ("mavctl_hash.c" in sources.sources) is hash_file and "mavctl_controller.h" in sources.files
        assert controller_hash(fake) in sources.files["mavctl_spec_hash.h"]
    assert calls == ["single", "single"]
    rules = export.makefile_text(CSources({}, ("mavctl_mpc.c", "osqp/src/mavctl_workspace.c"), ("osqp",)))
    assert "$(STRICT) $(EXTRA) $(INCLUDES) -c mavctl_mpc.c" in rules          # mavctl's own: -Werror
    assert "$(VENDOR) $(EXTRA) $(INCLUDES) -c osqp/src/mavctl_workspace.c" in rules   # solver code: relaxed


def test_export_onto_an_earlier_export_replaces_its_files(lqr, plants, tmp_path):
    export_controller(lqr, tmp_path / "p")
    other = design(plants("fruit_fly"), "pole_placement")
    result = export_controller(other, tmp_path / "p")
    assert json.loads((tmp_path / "p" / "controller.json").read_text())["spec_hash"] == result.spec_hash
    assert result.spec_hash in (tmp_path / "p" / "mavctl_spec_hash.h").read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["p"]          # no staging directory left


# -- the command line -------------------------------------------------------------------

def test_cli_export_writes_the_package(cli, tmp_path):
    done = cli("export", "fruit_fly", "lqr", "-o", str(tmp_path / "pkg"), "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["kind"] == "lqr" and (tmp_path / "pkg" / "mavctl_controller.c").is_file()


@pytest.mark.parametrize("args, message", [
    (["-o", "FILE"], "exists and is not a directory"),
    (["-o", "DIR/no/such"], "does not exist"),
    (["-o", "DIR/p", "--format", "cpp"], "invalid choice: 'cpp'"),
    (["-o", "DIR/p", "--precision", "half"], "invalid choice: 'half'"),
    ([], "required: -o"),
])
def test_cli_export_bad_input_is_one_line_exit_2(cli, tmp_path, args, message):
    (tmp_path / "file.txt").write_text("x")
    args = [a.replace("FILE", str(tmp_path / "file.txt")).replace("DIR", str(tmp_path)) for a in args]
    done = cli("export", "fruit_fly", "lqr", *args)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and message in done.stderr
    assert not (tmp_path / "p").exists()


def test_a_killed_exports_staging_directory_is_removed_by_the_next(lqr, tmp_path):
    dead = 2 ** 22 + 12345          # above the largest pid Linux gives (pid_max ≤ 2**22)
    stale = tmp_path / f".p.{dead}.tmp"
    (stale / "sub").mkdir(parents=True)
    mine = tmp_path / ".p.notapid.tmp"
    mine.mkdir()
    export_controller(lqr, tmp_path / "p")
    assert not stale.exists() and mine.exists()
