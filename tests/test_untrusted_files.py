"""Files that someone else wrote (hgrail_bench/harness/untrusted.py): a gzip bomb, a link, a
FIFO, a directory, JSON nested deeply, a state file whose arrays claim more than it holds,
markup in every field the leaderboard prints. Each is refused in one line (the leaderboard
still builds the other entries) or shown as plain text; the caps are lowered so that every
file here stays small."""

from __future__ import annotations

import functools
import gzip
import io
import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_leaderboard import _rewrite, mark_verified, official  # noqa: F401
from test_report import fake_run, tiny_config
from verifier_support import trust_test_verifier

from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.harness import untrusted
from hgrail_bench.harness.state_io import (
    FORMAT,
    SKELETON,
    VERSION,
    StateFileError,
    load_state,
    state_bytes,
)
from hgrail_bench.harness.storage import load_json
from hgrail_bench.leaderboard import ledger, signing
from hgrail_bench.leaderboard.schema import SubmissionError
from hgrail_bench.leaderboard.submissions import Build, build, submit, verify

DEEP = 200_000


@pytest.fixture
def board(tmp_path: Path, official: Path) -> Path:  # noqa: F811
    """A folder of submissions holding one good entry, verified."""
    run = fake_run(tmp_path / "run", tiny_config())
    folder = tmp_path / "submissions"
    folder.mkdir()
    mark_verified(folder, submit(run, "random", folder, "Good team", official))
    return folder


def _good(folder: Path) -> bytes:
    """The good entry's JSON."""
    return gzip.decompress(next(folder.glob("Good*.json.gz")).read_bytes())


def _built(folder: Path, official: Path, refused: str) -> tuple[Build, str]:  # noqa: F811
    """Build the board; the good entry is ranked, ``refused`` listed with its one-line
    reason (returned), in the README and on the page."""
    out = folder.parent / "board" / "README.md"
    out.parent.mkdir(exist_ok=True)
    result = build(folder, out, official, out_html=out.parent / "index.html")
    assert out.read_text() == result.text and "| 1 | Good team | random |" in result.text
    reasons = dict(result.refused)
    assert refused in reasons and "\n" not in reasons[refused], result.refused
    assert f"| {refused.replace('_', chr(92) + '_')} |" in result.text
    assert refused in (out.parent / "index.html").read_text()
    return result, reasons[refused]


def _one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


# -- submissions ------------------------------------------------------------------------------


def test_a_gzip_bomb_is_refused_at_its_cap(
    board: Path,
    official: Path,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr(untrusted, "MAX_SUBMISSION_BYTES", 1 << 20)
    bomb = board / "bomb.json.gz"
    bomb.write_bytes(gzip.compress(b" " * (8 << 20), 9))  # 8 KB that inflate to 8 MiB
    assert bomb.stat().st_size < 64 << 10
    _, why = _built(board, official, "bomb.json.gz")
    assert "exceeds the cap of 1 MiB" in why
    err = _one_line_error(["verify", str(bomb)], capsys)
    assert "bomb.json.gz: decompressed, it exceeds the cap of 1 MiB" in err


def test_a_plain_file_over_its_cap_is_refused_before_reading(
    board: Path,
    official: Path,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    size = len(_good(board))
    monkeypatch.setattr(untrusted, "MAX_SUBMISSION_BYTES", size + 10)
    (board / "big.json").write_text(json.dumps({"format": 3, "pad": "x" * size}))
    _, why = _built(board, official, "big.json")
    assert "over the cap of" in why


@pytest.mark.parametrize("kind", ["link to /dev/zero", "link to a submission", "fifo", "folder"])
def test_anything_but_a_regular_file_is_refused_unread(
    board: Path,
    official: Path,  # noqa: F811
    kind: str,
) -> None:
    path = board / "odd.json"
    if kind == "link to /dev/zero":
        path.symlink_to("/dev/zero")
    elif kind == "link to a submission":
        path.symlink_to(next(board.glob("Good*.json.gz")))
    elif kind == "fifo":
        os.mkfifo(path)  # opening one for reading would wait for a writer
    else:
        path.mkdir()
    _, why = _built(board, official, "odd.json")
    expected = {"fifo": "a FIFO", "folder": "a directory"}.get(kind, "a symbolic link")
    assert why.startswith(expected)
    with pytest.raises(SubmissionError, match=expected):
        verify(path, official)


def test_a_gzip_that_links_elsewhere_is_refused(board: Path, official: Path) -> None:  # noqa: F811
    (board / "zero.json.gz").symlink_to("/dev/zero")
    _, why = _built(board, official, "zero.json.gz")
    assert "symbolic link" in why


@pytest.mark.parametrize("where", ["whole file", "inside a field"])
def test_deep_json_in_a_submission_is_refused_in_one_line(
    board: Path,
    official: Path,  # noqa: F811
    where: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path = board / "deep.json"
    if where == "whole file":
        path.write_text("[" * DEEP + "]" * DEEP)
    else:
        text = _good(board).decode()
        path.write_text('{"extra": ' + "[" * DEEP + "]" * DEEP + ", " + text[1:])
    _, why = _built(board, official, "deep.json")
    assert f" deep, over the cap of {untrusted.MAX_JSON_DEPTH}" in why and "JSON nested 2000" in why
    _one_line_error(["verify", str(path)], capsys)


def test_any_failure_while_checking_refuses_that_file_only(
    board: Path,
    official: Path,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A failure that no check turned into a SubmissionError (here a RecursionError and a
    MemoryError planted in the model's validation) refuses its file; the rest is built."""
    from hgrail_bench.leaderboard import submissions

    (board / "other.json").write_bytes(_good(board).replace(b"Good team", b"Other"))
    checked = submissions.checked_submission

    def failing(path: Path, data: dict[str, Any]) -> Any:
        if path.name == "other.json":
            raise RecursionError("maximum recursion depth exceeded")
        return checked(path, data)

    monkeypatch.setattr(submissions, "checked_submission", failing)
    _, why = _built(board, official, "other.json")
    assert why == "nested too deeply to read"


def test_a_gzip_larger_than_the_cap_compressed_is_refused_unread(
    board: Path,
    official: Path,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A small member padded with megabytes (which hashing the file would read whole)."""
    size = len(_good(board))
    monkeypatch.setattr(untrusted, "MAX_SUBMISSION_BYTES", size + 10)
    (board / "padded.json.gz").write_bytes(gzip.compress(b"{}") + bytes(2 * size))
    _, why = _built(board, official, "padded.json.gz")
    assert "over the cap of" in why


def test_an_integer_of_too_many_digits_is_refused(board: Path, official: Path) -> None:  # noqa: F811
    (board / "digits.json").write_text('{"format": ' + "9" * 10_000 + "}")
    _, why = _built(board, official, "digits.json")
    assert why.startswith("not readable JSON")


# -- the ledger and run folders ---------------------------------------------------------------


def test_deep_json_in_the_ledger_is_one_line(
    board: Path,
    official: Path,  # noqa: F811
    capsys: pytest.CaptureFixture[str],
) -> None:
    path = ledger.ledger_path(board)
    with path.open("a") as handle:
        handle.write('{"sha256": "x", "seeds": ' + "[" * DEEP + "]" * DEEP + "}\n")
    with pytest.raises(UserError, match=r"ledger.jsonl:2: not a JSON line \(JSON nested"):
        ledger.read_ledger(path)
    out = board.parent / "README.md"
    _one_line_error(["leaderboard", "--submissions", str(board), "--out", str(out)], capsys)


def test_a_ledger_over_its_cap_or_not_a_file_is_one_line(
    board: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = ledger.ledger_path(board)
    monkeypatch.setattr(untrusted, "MAX_LEDGER_BYTES", 10)
    with pytest.raises(UserError, match="over the cap of 10 bytes"):
        ledger.read_ledger(path)
    path.unlink()
    path.symlink_to("/dev/zero")
    with pytest.raises(UserError, match="symbolic link"):
        ledger.read_ledger(path)


@pytest.mark.parametrize(
    "field",
    [
        {"seeds": {"exp2": ["x"]}},
        {"seeds": 5},
        {"cpu": {"simd": 3}},
        {"cpu": "x"},
        {"source": "x"},
        {"source": {"origin": 1}},
        {"declared": [1]},
    ],
)
def test_a_ledger_line_of_the_wrong_shape_is_one_line(
    board: Path,
    official: Path,  # noqa: F811
    field: dict[str, Any],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A line that a build would apply and print, with a field of another type than it
    reads: refused as the ledger is read, never a traceback halfway through the tables."""
    digest = ledger.file_digest(next(board.glob("Good*.json.gz")))
    ledger.append(ledger.ledger_path(board), {"sha256": digest, "passed": True, **field})
    with pytest.raises(UserError, match=r"ledger.jsonl:2: not a ledger line \("):
        ledger.read_ledger(ledger.ledger_path(board))
    out = board.parent / "README.md"
    _one_line_error(["leaderboard", "--submissions", str(board), "--out", str(out)], capsys)


def test_deep_json_in_a_run_folder_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = fake_run(tmp_path / "run", tiny_config())
    raw = run / "raw" / "oracle" / "seed_001.json"
    raw.write_text("[" * DEEP + "]" * DEEP)
    with pytest.raises(UserError, match="nested 200000 deep"):
        load_json(raw)
    err = _one_line_error(["report", str(run)], capsys)
    assert "seed_001.json is not read: JSON nested 200000 deep" in err


def test_json_depth_skips_strings_and_escapes() -> None:
    assert untrusted.json_depth(b'{"a": [1, "[[[\\"[[", {"b": "]]]"}]}') == 3
    assert untrusted.json_depth(b'"\\\\" [[]]') == 2
    assert untrusted.json_depth(b"1") == 0


# -- state files ------------------------------------------------------------------------------


def _npy(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=allow_pickle)
    return buffer.getvalue()


def _state_file(
    path: Path,
    npy: bytes,
    state: Any = None,
    compression: int = zipfile.ZIP_STORED,
    claimed: int | None = None,
) -> Path:
    """A state file of ``state`` (default: one array, member ``0.npy``) whose member holds
    ``npy``; ``claimed``: the size its central directory claims for it."""
    state = {"w": {"$": "array", "npy": "0.npy"}} if state is None else state
    skeleton = {"format": FORMAT, "version": VERSION, "state": state}
    with zipfile.ZipFile(path, "w", compression, allowZip64=True) as archive:
        archive.writestr(SKELETON, json.dumps(skeleton))
        archive.writestr("0.npy", npy)
        if claimed is not None:
            archive.getinfo("0.npy").file_size = claimed
    return path


def _refused(path: Path, match: str) -> str:
    with pytest.raises(StateFileError, match=match) as error:
        load_state(path)
    assert "\n" not in str(error.value) and str(error.value).startswith(str(path))
    return str(error.value)


def test_a_well_formed_state_file_still_loads(tmp_path: Path) -> None:
    path = _state_file(tmp_path / "ok.npz", _npy(np.arange(6.0).reshape(2, 3)))
    assert load_state(path)["w"].tolist() == [[0, 1, 2], [3, 4, 5]]
    written = tmp_path / "written.npz"
    written.write_bytes(state_bytes({"a": np.zeros(3), "b": np.ones((2, 2), np.int8)}))
    loaded = load_state(written)
    assert loaded["a"].flags.writeable and loaded["b"].dtype == np.int8


def test_a_huge_npy_header_is_refused_before_reading(tmp_path: Path) -> None:
    npy = b"\x93NUMPY\x02\x00" + (1 << 31).to_bytes(4, "little") + b"{" * 100
    _refused(_state_file(tmp_path / "s.npz", npy), "a .npy header of 2147483648 bytes")


def test_a_shape_larger_than_the_member_is_refused(tmp_path: Path) -> None:
    header = np.lib.format.header_data_from_array_1_0(np.zeros(1))
    header["shape"] = (1 << 40,)
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, header)
    _refused(_state_file(tmp_path / "s.npz", buffer.getvalue()), "needs 8796093022208 bytes")


def test_an_object_array_is_refused(tmp_path: Path) -> None:
    npy = _npy(np.array([None, 1], dtype=object), allow_pickle=True)
    _refused(_state_file(tmp_path / "s.npz", npy), "Python objects")


def test_a_deflated_bomb_is_refused_by_its_ratio(tmp_path: Path) -> None:
    npy = _npy(np.zeros(1 << 20))  # 8 MiB that deflate to some 8 KB
    path = _state_file(tmp_path / "s.npz", npy, compression=zipfile.ZIP_DEFLATED)
    assert path.stat().st_size < 64 << 10
    _refused(path, "more than 10 times")


def test_a_member_claiming_a_huge_size_is_refused(tmp_path: Path) -> None:
    path = _state_file(tmp_path / "s.npz", _npy(np.zeros(4)), claimed=1 << 40)
    _refused(path, "stored but claims another size")
    deflated = _state_file(
        tmp_path / "d.npz", _npy(np.zeros(4)), compression=zipfile.ZIP_DEFLATED, claimed=1 << 40
    )
    _refused(deflated, "inflates 1099511627776 bytes")


def test_members_over_the_cap_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(untrusted, "MAX_STATE_BYTES", 1000)
    _refused(_state_file(tmp_path / "s.npz", _npy(np.zeros(200))), "exceed the cap")


def test_an_array_named_twice_is_refused(tmp_path: Path) -> None:
    twice = {"a": {"$": "array", "npy": "0.npy"}, "b": {"$": "array", "npy": "0.npy"}}
    _refused(_state_file(tmp_path / "s.npz", _npy(np.zeros(4)), twice), "named twice")


def test_a_deep_skeleton_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "s.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr(SKELETON, "[" * DEEP + "]" * DEEP)
    _refused(path, f"nested {DEEP} deep")


def test_a_fifo_state_file_is_refused_without_waiting(tmp_path: Path) -> None:
    path = tmp_path / "seed_000.npz"
    os.mkfifo(path)
    _refused(path, "a FIFO, not a regular file")


# -- markup -----------------------------------------------------------------------------------

MARKUP = [
    "<script>alert(1)</script>",
    "<img src=x onerror=alert(1)>",
    "[link](javascript:x)",
    "a|b",
    "`code`",
]
#: what must not appear: in Markdown, a tag, a link, a cell's end or a code span; in HTML, a tag
RAW_MARKDOWN = ["<script", "<img src=x", "[link](", "a|b", "`code`"]
RAW_HTML = ["<script", "<img src=x", "<code>code</code>"]


def _no_raw_markup(text: str, raw: list[str]) -> None:
    for found in raw:
        assert found not in text, found


def test_markup_in_every_field_is_plain_text(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """Names (tables and the open-problems line), systems, the code and verification cells
    from the ledger, a failed re-run's reason and a refused file's reason: no raw markup in
    README.md or index.html."""
    evil = " ".join(MARKUP)
    config = tiny_config(systems={evil: {"type": "random"}, "random": {}})
    run = fake_run(tmp_path / "run", config)
    folder = tmp_path / "submissions"
    folder.mkdir()
    ranked = submit(run, evil, folder / "ranked.json", evil, official)
    failed = submit(run, "random", folder / "failed.json", evil, official)
    _rewrite(failed, lambda d: d.update(name=evil + " failed"))
    (folder / "refused.json").write_text(json.dumps({"format": evil}))
    parts = ["exp2"]
    key = signing.load_private_key()
    assert key is not None
    trust_test_verifier(folder)  # the ledger's strings as a listed verifier signed them
    sign = functools.partial(signing.sign, private=key)
    ledger.append(
        ledger.ledger_path(folder),
        sign(
            {
                "sha256": ledger.file_digest(ranked),
                "passed": True,
                "when": evil,
                "cpu": {"model": evil, "machine": evil, "family": evil},
                "seeds": {part: [0, 1] for part in parts},
                "source": {"origin": "entry point", "distribution": evil, "version": evil},
                "declared": {"privileged": [], "perception": evil, "scripted_motion": evil},
            }
        ),
    )
    ledger.append(
        ledger.ledger_path(folder),
        sign({"sha256": ledger.file_digest(failed), "passed": False, "reason": evil}),
    )
    out = tmp_path / "board" / "README.md"
    out.parent.mkdir()
    result = build(folder, out, official, out_html=out.parent / "index.html")
    text, page = out.read_text(), (out.parent / "index.html").read_text()
    assert [name for name, _ in result.refused] == ["refused.json"]
    assert "Open problems" in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert text.count("\\[link\\](javascript:x)") >= 5  # name, system, code, verified, status
    _no_raw_markup(text, RAW_MARKDOWN)
    _no_raw_markup(page, RAW_HTML)


def test_markup_in_an_open_problems_line_is_plain_text() -> None:
    """The open-problems line names the best entry of each unsolved depth in prose."""
    from hgrail_bench.leaderboard.tables import TrackRanking, markdown_tables
    from hgrail_bench.leaderboard.tracks import LEARNT

    evil = " ".join(MARKUP)
    entry = {"name": evil, "privileged": False, "scripted_motion": False}
    entry["first_skill_competence"] = 0.0
    lines = markdown_tables(
        [entry],
        [("name", lambda e: e["name"]), ("final", lambda e: "0.40")],
        "exp1",
        {LEARNT: TrackRanking("rule", list, "final")},
        lambda entries: {"3": (0.4, f"{evil} / {evil}")},
    )
    problems = next(line for line in lines if line.startswith("Open problems"))
    assert "depth 3 (best: &lt;script&gt;alert(1)&lt;/script&gt;" in problems
    _no_raw_markup("\n".join(lines), RAW_MARKDOWN)


def test_controls_and_bidi_overrides_do_not_reach_a_table_or_a_terminal(
    tmp_path: Path,
    official: Path,  # noqa: F811
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from hgrail_bench.leaderboard import schema
    from hgrail_bench.leaderboard.tables import markdown_text

    monkeypatch.setattr(schema, "DEFAULT_OFFICIAL_DIR", official)

    name = "Good\u202e team\x1b[31m"
    assert markdown_text(name) == "Good team [31m".replace("[", "\\[")
    run = fake_run(tmp_path / "run", tiny_config())
    path = submit(run, "random", tmp_path / "n.json", "x", official)
    _rewrite(path, lambda d: d.update(name=name))
    # such a name is no entry's name: refused in one line, which shows no escape either
    assert main(["verify", str(path)]) == 2
    captured = capsys.readouterr()
    err = captured.err
    assert "name is not one line of printable characters" in err
    assert "\x1b" not in err and "\u202e" not in err and err.count("\n") == 1
    assert captured.out == ""


#: GitHub's autolinks of bare text (GFM's extension), and where each would start
AUTOLINKS = [
    "http://evil.example/x",
    "HTTPS://EVIL.EXAMPLE",
    "ftp://evil.example",
    "www.evil.example",
    "(WWW.evil.example)",
    "team@evil.example",
    "mailto:team@evil.example",
    "xmpp:team@evil.example/x",
]
#: an autolink's trigger left in Markdown: a scheme's ``://`` not escaped, a ``www.`` that
#: starts a word, an ``@`` right after an address's local part
AUTOLINK_TRIGGER = re.compile(r"(?<!\\)://|(?<![0-9A-Za-z\\])www\.|[0-9A-Za-z._+-]@", re.I)


@pytest.mark.parametrize("name", AUTOLINKS)
def test_a_bare_url_or_address_is_no_autolink(name: str) -> None:
    """GitHub links a bare URL or address with no Markdown syntax at all; the escaped text
    keeps none of their triggers and reads the same."""
    from hgrail_bench.leaderboard.tables import markdown_text

    shown = markdown_text(name)
    assert AUTOLINK_TRIGGER.search(name) and not AUTOLINK_TRIGGER.search(shown)
    # what a reader sees: CommonMark's escapes undone, the zero-width space invisible
    unescaped = re.sub(r"\\(.)", r"\1", shown).replace("&#8203;", "").replace("&amp;", "&")
    assert unescaped == name


def test_an_entry_named_by_a_url_is_no_link_in_the_leaderboard(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """A name (and a system) that is a bare URL, a www. address and an e-mail address: the
    README's tables (ranked and not) and open-problems line carry no autolink trigger."""
    evil = "http://evil.example www.evil.example a@evil.example"
    config = tiny_config(systems={evil: {"type": "random"}})
    run = fake_run(tmp_path / "run", config)
    folder = tmp_path / "submissions"
    folder.mkdir()
    ranked = submit(run, evil, folder / "ranked.json", evil, official)
    mark_verified(folder, ranked)
    submit(run, evil, folder / "unverified.json", evil + " 2", official)
    out = tmp_path / "board" / "README.md"
    out.parent.mkdir()
    build(folder, out, official, out_html=None)
    text = out.read_text()
    assert "Open problems" in text and "evil.example" in text
    assert not AUTOLINK_TRIGGER.search(text), AUTOLINK_TRIGGER.search(text)


@pytest.mark.parametrize(
    ("name", "why"),
    [
        ("x" * 101, "is longer than 100 characters"),
        ("tab\there", "is not one line of printable characters"),
        ("zero\u200bwidth", "is not one line of printable characters"),
        ("   ", "is blank"),
    ],
)
def test_a_name_is_one_short_line_of_printable_text(
    tmp_path: Path,
    official: Path,  # noqa: F811
    name: str,
    why: str,
) -> None:
    """A name that submit refuses is refused in a file too (the model's rule): a fabricated
    file cannot carry what the command would not write."""
    run = fake_run(tmp_path / "run", tiny_config())
    with pytest.raises(UserError, match=f"name {why}"):
        submit(run, "random", tmp_path / "s.json", name, official)
    path = submit(run, "random", tmp_path / "n.json", "fine", official)
    _rewrite(path, lambda d: d.update(name=name))
    with pytest.raises(SubmissionError, match=f"name {why}"):
        verify(path, official)
