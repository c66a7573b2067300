"""Every configuration file is bounded before use: regular, small, UTF-8, shallow, with few expandable aliases."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from agent.errors import ConfigError, FormationError
from agent.files import MAX_FILE_BYTES, MAX_YAML_DEPTH, read_text_file, read_yaml, read_yaml_documents


def _problem(exc: pytest.ExceptionInfo[ConfigError]) -> str:
    assert len(exc.value.problems) == 1
    return exc.value.problems[0]


def test_a_regular_utf8_file_is_read(tmp_path: Path) -> None:
    f = tmp_path / "ok.yaml"
    f.write_text("name: héxagone\nagents: [1, 2]\n", encoding="utf-8")
    assert read_yaml(f, ConfigError) == {"name": "héxagone", "agents": [1, 2]}


def test_missing_file_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as exc:
        read_text_file(tmp_path / "nope.yaml", ConfigError)
    assert exc.value.source.endswith("nope.yaml") and "cannot read" in _problem(exc)


def test_non_utf8_names_the_byte_and_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_bytes(b"name: x\nother: \xff\xfe\n")
    with pytest.raises(FormationError) as exc:
        read_yaml_documents(f, FormationError)
    assert exc.value.problems == ["not UTF-8 text (byte 15, line 2)"]


def test_a_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    f = tmp_path / "fifo.yaml"
    os.mkfifo(f)
    with pytest.raises(ConfigError) as exc:
        read_text_file(f, ConfigError)
    assert _problem(exc) == "not a regular file"


def test_a_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as exc:
        read_text_file(tmp_path, ConfigError)
    assert _problem(exc) == "not a regular file"


def test_an_oversized_file_is_refused_before_reading(tmp_path: Path) -> None:
    f = tmp_path / "big.yaml"
    with f.open("wb") as fh:
        fh.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(ConfigError) as exc:
        read_text_file(f, ConfigError)
    assert f"{MAX_FILE_BYTES + 1} bytes" in _problem(exc)


@pytest.mark.parametrize("opener", ["[", "{a: ", "- "])
def test_deep_nesting_is_refused_with_one_line(tmp_path: Path, opener: str) -> None:
    f = tmp_path / "deep.yaml"
    if opener == "- ":
        f.write_text("".join("  " * i + "-\n" for i in range(200)))
    else:
        f.write_text("a: " + opener * 100_000 + "\n")
    with pytest.raises(ConfigError) as exc:
        read_yaml(f, ConfigError)
    # libyaml's scanner refuses past 1000 levels before ours counts to 64: either way one line on the nesting
    assert f"nested more than {MAX_YAML_DEPTH} levels deep" in _problem(exc) or "nesting depth" in _problem(exc)


def test_nesting_at_the_limit_is_read(tmp_path: Path) -> None:
    f = tmp_path / "ok.yaml"
    f.write_text("[" * MAX_YAML_DEPTH + "]" * MAX_YAML_DEPTH + "\n")
    value = read_yaml(f, ConfigError)
    for _ in range(MAX_YAML_DEPTH - 1):
        assert isinstance(value, list) and len(value) == 1
        value = value[0]
    assert value == []


def test_an_alias_bomb_is_refused(tmp_path: Path) -> None:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
    f = tmp_path / "bomb.yaml"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError) as exc:
        read_yaml(f, ConfigError)
    assert "with its aliases expanded" in _problem(exc)


def test_a_self_referring_alias_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "loop.yaml"
    f.write_text("agents: &a [*a]\n")
    with pytest.raises(ConfigError) as exc:
        read_yaml(f, ConfigError)
    assert "refers to a value that contains it" in _problem(exc)


def test_a_few_aliases_are_fine(tmp_path: Path) -> None:
    f = tmp_path / "alias.yaml"
    f.write_text("base: &b {x: 1}\nother: *b\n")
    assert read_yaml(f, ConfigError) == {"base": {"x": 1}, "other": {"x": 1}}


def test_two_documents_where_one_is_expected(tmp_path: Path) -> None:
    f = tmp_path / "two.yaml"
    f.write_text("a: 1\n---\nb: 2\n")
    with pytest.raises(ConfigError) as exc:
        read_yaml(f, ConfigError)
    assert _problem(exc) == "holds 2 YAML documents, expected one"


def test_invalid_yaml_is_one_line(tmp_path: Path) -> None:
    f = tmp_path / "broken.yaml"
    f.write_text("a: [1, 2\nb: }\n")
    with pytest.raises(ConfigError) as exc:
        read_yaml(f, ConfigError)
    assert _problem(exc).startswith("not valid YAML:") and "\n" not in _problem(exc)


def test_json_written_is_strict_and_counts_what_it_replaced(tmp_path: Path) -> None:
    import json

    import numpy as np

    from agent.files import finite_json, write_json

    value = {"a": float("nan"), "b": [1.0, float("inf"), np.float64(-np.inf)], "c": np.array([1.5, np.nan]), "d": 2}
    cleaned, replaced = finite_json(value)
    assert replaced == 4
    assert cleaned == {"a": None, "b": [1.0, None, None], "c": [1.5, None], "d": 2}
    write_json(tmp_path / "out.json", value)
    text = (tmp_path / "out.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict constant {c}")) == cleaned
