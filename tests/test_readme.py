"""The README's synthesis script runs as it stands, and the README documents every CLI option."""

import re

from mavctl.vehicle import load_vehicle

from conftest import ROOT, run_cli


def _readme():
    return (ROOT / "README.md").read_text()


def test_readme_synthesis_script_runs(capsys):
    section = _readme().split("## From a script", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    assert out.count("peak roll") == 3


def test_readme_controller_protocol_script_runs(capsys):
    section = _readme().split("### The controller protocol", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    difference = float(re.search(r"largest state difference: (\S+)", out).group(1))
    assert difference < 1e-8  # SI states; the closed-loop test checks 1e-9 of each state's scale
    assert "Hold passes: True" in out


def test_readme_starts_with_the_two_commands():
    lines = _readme().splitlines()
    block = lines[lines.index("```") + 1: lines.index("```", lines.index("```") + 1)]
    assert block == ['pip install . && mavctl report --all', 'pip install ".[test]" && python -m pytest']
    # .ci/run runs that same command, as a command (not a comment), in a fresh environment
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert any(line.startswith("(fresh ") and '&& pip install ".[test]" && python -m pytest)' in line for line in ci)


def test_readme_describes_every_cli_option():
    readme = _readme()
    top = run_cli("--help").stdout
    commands = re.findall(r"^    (\w+)\s{2,}", top, re.M)
    assert set(commands) >= {"analyze", "trim", "plant", "design", "verify", "report"}
    for command in commands:
        assert f"mavctl {command}" in readme, command
        help_text = run_cli(command, "--help").stdout
        for option in set(re.findall(r"(--[a-z][a-z-]+)", help_text)) - {"--help"}:
            assert option in readme, (command, option)


def test_readme_vehicle_example_is_a_valid_vehicle_file(tmp_path):
    block = re.search(r"## Vehicle files.*?```toml\n(.*?)```", _readme(), re.S).group(1)
    path = tmp_path / "example.toml"
    path.write_text(block)
    v = load_vehicle(path)
    assert v.name == "fruit_fly" and v.chord_table is not None
