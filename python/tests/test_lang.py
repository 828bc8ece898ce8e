"""check / compile / graph / rationalize: the same data as the command line's JSON and text."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import rpgc
from conftest import SPECS

BAD_SPEC = """algorithm broken
base p
p -> (p, q) : 1
q -> (p, p) : x
"""


@pytest.fixture
def bad_spec(tmp_path) -> Path:
    path = tmp_path / "broken.rpg"
    path.write_text(BAD_SPEC)
    return path


def test_a_bad_spec_gives_the_cli_s_diagnostics_with_codes(bad_spec, cli):
    diagnostics = rpgc.check(bad_spec)
    assert diagnostics and all(d.code.startswith("rpgc::") for d in diagnostics)
    assert any(d.is_error for d in diagnostics)
    first = diagnostics[0]
    assert first.line is not None and first.column is not None
    p = cli("check", bad_spec, "--format", "json", check=False)
    assert p.returncode == 1
    expected = json.loads(p.stdout)["files"][0]["diagnostics"]
    assert [d.to_dict() for d in diagnostics] == expected


def test_spec_text_is_checked_like_its_file(bad_spec):
    from_text = rpgc.check(BAD_SPEC)
    from_file = rpgc.check(str(bad_spec))
    assert [(d.code, d.line, d.column, d.message) for d in from_text] == [
        (d.code, d.line, d.column, d.message) for d in from_file
    ]


def test_a_clean_spec_has_no_errors():
    assert not [d for d in rpgc.check(SPECS / "ad_rpg.rpg") if d.is_error]


def test_a_missing_file_is_an_input_diagnostic(tmp_path):
    [d] = rpgc.check(tmp_path / "nope.rpg")
    assert d.code == "rpgc::input" and d.is_error and d.line is None


def test_compile_equals_the_cli_json(cli):
    spec = SPECS / "ad_rpg.rpg"
    assert rpgc.compile(spec) == json.loads(cli("compile", spec, "--json").stdout)
    with_sets = rpgc.compile(spec, sets={"n": 3})
    assert with_sets == json.loads(cli("compile", spec, "--json", "--set", "n=3").stdout)
    assert len(with_sets["agents"]) == 6


def test_compile_of_a_bad_spec_raises_its_diagnostics(bad_spec):
    with pytest.raises(rpgc.SpecError) as raised:
        rpgc.compile(bad_spec)
    e = raised.value
    assert e.code in e.codes and e.code.startswith("rpgc::")
    assert e.codes == [d.code for d in rpgc.check(bad_spec)]
    assert isinstance(e, rpgc.RpgcError)


def test_graph_equals_the_cli_json_and_dot(cli):
    spec = SPECS / "ad.rpg"
    assert rpgc.graph(spec) == json.loads(cli("graph", spec, "--format", "json").stdout)
    assert rpgc.graph(spec, format="dot") == cli("graph", spec, "--format", "dot").stdout
    with pytest.raises(rpgc.ArgumentError):
        rpgc.graph(spec, format="svg")


def test_rationalize_equals_the_cli_text(cli):
    spec = SPECS / "ad.rpg"
    assert rpgc.rationalize(spec, eps=0.2) == cli("rationalize", spec, "--eps", "0.2").stdout
    text = rpgc.rationalize(spec)
    assert not [d for d in rpgc.check(text) if d.is_error]
    with pytest.raises(rpgc.ArgumentError):
        rpgc.rationalize(spec, eps=1.5)


def test_sets_must_be_finite_numbers():
    with pytest.raises(rpgc.ArgumentError):
        rpgc.compile(SPECS / "ad.rpg", sets={"lambda": float("nan")})
    with pytest.raises(rpgc.ArgumentError):
        rpgc.compile(SPECS / "ad.rpg", sets={"a-b": 1})


def test_python_m_rpgc_is_the_command_line(bad_spec, cli):
    import subprocess
    import sys

    mine = subprocess.run(
        [sys.executable, "-m", "rpgc", "check", str(bad_spec), "--format", "json"],
        capture_output=True,
        text=True,
    )
    theirs = cli("check", bad_spec, "--format", "json", check=False)
    assert (mine.returncode, mine.stdout) == (theirs.returncode, theirs.stdout)
