"""pipeline.parent_config_note: a sideslip.toml found above the log's folder that knows nothing of it."""

from __future__ import annotations

from formats.config import load_config
from sideslip_cli.pipeline import parent_config_note


def _config(folder, manoeuvre_file: str | None):
    text = "[channels]\n" + (f'[[manoeuvre]]\nfile = "{manoeuvre_file}"\nname = "x"\n' if manoeuvre_file else "")
    (folder / "sideslip.toml").write_text(text)
    return folder / "sideslip.toml", load_config(folder / "sideslip.toml")


def test_a_config_from_a_parent_folder_that_names_none_of_the_logs_is_noted(tmp_path):
    """Before: last month's sideslip.toml two folders up ran today's logs without a word."""
    day = tmp_path / "2026-12" / "day2"
    day.mkdir(parents=True)
    log = day / "lc.blf"
    path, config = _config(tmp_path, "day1/lc.blf")
    note = parent_config_note(log, path, config)
    assert note is not None and str(path) in note and "day2/" in note and "2 folders up" in note
    assert "--config" in note


def test_no_note_beside_the_log_or_when_the_config_names_the_log(tmp_path):
    sub = tmp_path / "day1"
    sub.mkdir()
    path, config = _config(tmp_path, "lc.blf")           # a bare name matches the log below
    assert parent_config_note(sub / "lc.blf", path, config) is None
    path, config = _config(sub, None)                     # the log's own folder
    assert parent_config_note(sub / "lc.blf", path, config) is None
