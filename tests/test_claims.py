"""Tests for tools/claims.py: the tracked docs pass; doctored headlines, a one-digit change of any
claimed number, an unsourced number and a vanished UNTRACKED snippet each fail with a line
naming what is wrong; --write rewrites exactly the timing numbers whose source moved; an
estimate passes within 1.5x of its step time and fails at 2x; a malformed claims table
(tools/claims.toml) is a one-line error naming the entry, exit status 2 from the command.
Every check runs on temporary copies of the docs (and, where a source changes, of runs/ or
out/).

    pytest -q tests/test_claims.py     # slow: a full claims check per doctored copy
"""
import json
import re
import shutil

import pytest

from tools import claims
from common import OUT_DIR, RUNS_DIR
from conftest import ROOT, run_script


def docs_copy(tmp_path, edit=None, name="README.md"):
    """The tracked docs copied into tmp_path/docs, the doc `name` passed through edit(text)."""
    d = tmp_path / "docs"
    d.mkdir(exist_ok=True)
    for doc in claims.DOCS:
        if (ROOT / doc).exists():
            (d / doc).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(ROOT / doc, d / doc)
    if edit is not None:
        p = d / name
        p.write_text(edit(p.read_text()))
    return d


def doc_holding(needle):
    """The one tracked doc of claims.DOCS whose text holds needle."""
    names = [n for n in claims.DOCS if (ROOT / n).exists() and needle in (ROOT / n).read_text()]
    assert len(names) == 1, f"{needle!r} is in {names}"
    return names[0]


def replace_once(text, old, new):
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times"
    return text.replace(old, new)


def line_of(text, needle):
    return text[:text.index(needle)].count("\n") + 1


def test_tracked_docs_pass():
    assert claims.check(ROOT, RUNS_DIR, OUT_DIR) == []


# v3's hard latency as the docs write it (a timing: `tools.claims --write` follows the tracked
# run, so the doctored context is built from it) and a wrong value for it
V3_HARD_MS = f"{json.loads((RUNS_DIR / 'cv_v3_hard' / 'metrics.json').read_text())['latency_ms']:.1f}"
V3_DOCTORED = f"{float(V3_HARD_MS) + 2.0:.1f}"
# the seed-recipe network's batch-1 ONNX latency, likewise a timing the docs follow
NET_MS = f"{json.loads((RUNS_DIR / 'cnn_softargmax_hard' / 'onnx_report.json').read_text())['latency']['onnx_1t_ms']:.2f}"
NET_DOCTORED = f"{float(NET_MS) + 0.1:.2f}"
# (context as the docs have it, the doctored context, written token, expected token,
# source named in the message). Seven of these passed the old pooled check.
DOCTORED = [
    ("**0.029 mm median / 0.126 mm p95**", "**0.031 mm median / 0.126 mm p95**", "0.031",
     "0.029", "runs/cv_v3_hard/metrics.json median_xy_mm"),
    ("**0.029 mm median / 0.126 mm p95**", "**0.029 mm median / 0.136 mm p95**", "0.136",
     "0.126", "runs/cv_v3_hard/metrics.json p95_xy_mm"),
    ("closes **96.5 %**", "closes **97.5 %**", "97.5", "96.5", "derived 'v2 gap closed % hard'"),
    (f"({NET_MS} ms through ONNX Runtime, against {V3_HARD_MS} ms",
     f"({NET_DOCTORED} ms through ONNX Runtime, against {V3_HARD_MS} ms",
     NET_DOCTORED, NET_MS, "runs/cnn_softargmax_hard/onnx_report.json latency.onnx_1t_ms"),
    (f"({NET_MS} ms through ONNX Runtime, against {V3_HARD_MS} ms",
     f"({NET_MS} ms through ONNX Runtime, against {V3_DOCTORED} ms",
     V3_DOCTORED, V3_HARD_MS, "runs/cv_v3_hard/metrics.json latency_ms"),
    ("precision (0.14 / 0.75 mm", "precision (0.13 / 0.75 mm", "0.13", "0.14",
     "runs/hybrid_field/metrics.json median_xy_mm"),
    ("precision (0.14 / 0.75 mm", "precision (0.14 / 0.74 mm", "0.74", "0.75",
     "runs/hybrid_field/metrics.json p95_xy_mm"),
    ("handed over 20 of 2 000", "handed over 21 of 2 000", "21", "20",
     "runs/hybrid_field/metrics.json n_searched"),
    ("(97.5 % within 5 mm with four", "(99.5 % within 5 mm with four", "99.5", "97.5",
     "out/robustness.json rows.CNN centre head (24 k), field-trained.cells.distract4.within_5mm"),
    ("2.3 times the multiply-adds", "2.9 times the multiply-adds", "2.9", "2.3",
     "derived 'map32/map16 MACs'"),
    ("with 4.8× fewer parameters", "with 4.9× fewer parameters", "4.9", "4.8",
     "derived 'flat/softargmax params'"),
]


@pytest.mark.parametrize("old, new, written, expected, source", DOCTORED,
                         ids=[f"{d[2]}-for-{d[3]}" for d in DOCTORED])
def test_doctored_headline_fails_naming_line_tokens_and_source(tmp_path, old, new, written,
                                                                expected, source):
    name = doc_holding(old)
    text = (ROOT / name).read_text()
    d = docs_copy(tmp_path, lambda t: replace_once(t, old, new), name)
    problems = claims.check(d, RUNS_DIR, OUT_DIR)
    want = f"{name} line {line_of(text, old)}: {written} should read {expected} ({source}"
    assert any(p.startswith(want) for p in problems), "\n".join(problems)
    print(next(p for p in problems if p.startswith(want)))


def bump(token):
    """token with its last written digit raised by one (carrying), format kept."""
    m = re.fullmatch(r"([+\-−]?)([\d .]+?)(e[\-−]?\d+)?", token)
    sign, core, exp = m.group(1), list(m.group(2)), m.group(3) or ""
    i = len(core) - 1
    while i >= 0:
        if core[i].isdigit():
            if core[i] != "9":
                core[i] = str(int(core[i]) + 1)
                break
            core[i] = "0"
        i -= 1
    else:
        core.insert(0, "1")
    return sign + "".join(core) + exp


def test_bump():
    assert [bump(t) for t in ("0.029", "2 000", "−0.0003", "8.0e-7", "99", "3.12")] == \
        ["0.030", "2 001", "−0.0004", "8.1e-7", "100", "3.13"]


def test_every_claimed_number_is_checked():
    """Changing any marked number of any claim by one unit in its last digit (an estimate:
    doubling it) makes the check fail on that claim: no entry is decorative."""
    docs = claims.read_docs(ROOT)
    T = claims.Tracked(RUNS_DIR, OUT_DIR)
    assert claims.evaluate(docs, T)[0] == []
    missed = []
    for c in claims.CLAIMS:
        name, m = next((n, m) for n, text in docs.items() for m in c.pattern.finditer(text))
        for i in range(len(c.sources)):
            tok, a, b = m.group(i + 1), m.start(i + 1), m.end(i + 1)
            new = f"{2 * float(tok):g}" if c.kind == "estimate" else bump(tok)
            doctored = dict(docs, **{name: docs[name][:a] + new + docs[name][b:]})
            problems = claims.evaluate(doctored, T)[0]
            if not any(f"[claim {c.id}]" in p or f"claim {c.id} " in p for p in problems):
                missed.append(f"{c.id} #{i}: {tok} -> {new}")
    assert missed == []


def test_unsourced_number_fails(tmp_path):
    d = docs_copy(tmp_path, lambda t: replace_once(
        t, "## What the numbers say\n", "## What the numbers say\n\nA new figure: 0.123 mm.\n"),
        doc_holding("## What the numbers say\n"))
    problems = claims.check(d, RUNS_DIR, OUT_DIR)
    assert len(problems) == 1 and "0.123 has no source" in problems[0], problems


def test_vanished_untracked_snippet_fails(tmp_path):
    d = docs_copy(tmp_path, lambda t: replace_once(t, " (the review counted\n   81)", ""),
                  doc_holding(" (the review counted\n   81)"))
    problems = claims.check(d, RUNS_DIR, OUT_DIR)
    assert len(problems) == 1 and "UNTRACKED entry no longer in the docs" in problems[0], problems


def test_phrases_are_found_in_whichever_doc_holds_them(tmp_path):
    # moving a section from one doc to another needs no table edit: FINDINGS.md and
    # CORRECTIONS.md folded back into the README pass, and so does the README's "Quick
    # start" moved into FINDINGS.md
    d = docs_copy(tmp_path)
    texts = {n: (d / n).read_text() for n in claims.DOCS}
    (d / "README.md").write_text("\n".join(texts.values()))
    for n in claims.DOCS[1:]:
        (d / n).unlink()
    assert claims.check(d, RUNS_DIR, OUT_DIR) == []
    head, rest = texts["README.md"].split("## Quick start", 1)
    quick, tail = rest.split("\n## ", 1)
    (d / "README.md").write_text(head + "## " + tail)
    (d / "FINDINGS.md").write_text(texts["FINDINGS.md"] + "\n## Quick start" + quick)
    for n in claims.DOCS[2:]:
        (d / n).write_text(texts[n])
    assert claims.check(d, RUNS_DIR, OUT_DIR) == []


def linked_copy(src, dst):
    """dst mirrors src with a symlink per file, so single files can be replaced cheaply."""
    for p in src.rglob("*"):
        q = dst / p.relative_to(src)
        if p.is_dir():
            q.mkdir(parents=True, exist_ok=True)
        else:
            q.parent.mkdir(parents=True, exist_ok=True)
            q.symlink_to(p)


def replace_json(path, edit):
    obj = json.loads(path.read_text())
    edit(obj)
    path.unlink()
    path.write_text(json.dumps(obj))


def test_write_rewrites_only_the_moved_timing_numbers(tmp_path):
    runs = tmp_path / "runs"
    linked_copy(RUNS_DIR, runs)

    def edit(m):
        m["latency_ms"] = 9.1234          # a timing: re-measured
        m["median_xy_mm"] = 0.0333        # not a timing: --write must leave it to the check
    replace_json(runs / "cv_v3_hard/metrics.json", edit)
    d = docs_copy(tmp_path)
    before = {n: (d / n).read_text() for n in claims.DOCS}
    changed = claims.write(d, runs, OUT_DIR)
    after = {n: (d / n).read_text() for n in claims.DOCS}
    # the claims that quote cv_v3_hard's latency now, and nothing else
    quoting = [c for c in claims.CLAIMS
               if any(s.spec == "cv_v3_hard:latency_ms" for s in c.sources)]
    # (Correction 9 quotes the 7.5 ms its commit measured: pinned to git, never rewritten)
    assert {c.id for c in quoting} == {"head-speed", "say5-latency", "model-cost"}
    was = V3_HARD_MS                       # as the docs write the tracked run's latency
    assert sorted(changed) == [("FINDINGS.md", was, "9.1"), ("FINDINGS.md", was, "9.1"),
                               ("README.md", was, "9.1")]
    assert after["README.md"] == before["README.md"].replace(f"{was} ms for v3", "9.1 ms for v3")
    assert after["FINDINGS.md"] == before["FINDINGS.md"].replace(
        f"against {was} ms", "against 9.1 ms").replace(f"costs {was} ms", "costs 9.1 ms")
    assert after["CORRECTIONS.md"] == before["CORRECTIONS.md"]
    assert after["docs/v3.md"] == before["docs/v3.md"]
    problems = claims.check(d, runs, OUT_DIR)
    assert problems and all("should read 0.033" in p for p in problems), problems


@pytest.mark.parametrize("factor, ok", [(2.0, False), (1 / 2.0, False), (1.3, True),
                                        (1 / 1.3, True)])
def test_estimate_tolerance(tmp_path, factor, ok):
    out = tmp_path / "out"
    linked_copy(OUT_DIR, out)
    replace_json(out / "step_times.json",
                 lambda s: s.update(verify_s=s["verify_s"] * factor))
    problems = claims.check(ROOT, RUNS_DIR, out)
    if ok:
        assert problems == []
    else:
        assert len(problems) == 1 and "[claim quick-start-verify]" in problems[0], problems
        assert "an estimate: within 1.5x" in problems[0]


def test_bad_source_is_a_one_line_error():
    with pytest.raises(claims.UserError, match="unknown derived"):
        claims.Claim("x", "a {1} b", "=no such figure")
    with pytest.raises(claims.UserError, match="marks 1 numbers but names 2"):
        claims.Claim("x", "a {1} b", "K:img px", "K:img px")


def test_every_is_an_exact_count(tmp_path):
    # "every answer is within 5 mm (100 %)": one miss in 2 000 rounds to 100 % but fails
    runs = tmp_path / "runs"
    linked_copy(RUNS_DIR, runs)
    replace_json(runs / "hybrid_field/metrics.json", lambda m: m.update(within_5mm=0.9995))
    problems = claims.check(ROOT, runs, OUT_DIR)
    assert any("[claim fr-hybrid]" in p and "is not exactly" in p for p in problems), problems


def test_one_number_for_several_quantities_checks_each(tmp_path):
    # "2 000 val images each of hard and field": one field row scored on fewer images fails
    out = tmp_path / "out"
    linked_copy(OUT_DIR, out)

    def edit(h):
        next(iter(h["results"]["field"].values()))["n"] = 1999
    replace_json(out / "holdout.json", edit)
    problems = claims.check(ROOT, RUNS_DIR, out)
    assert [p for p in problems if "[claim holdout-sizes]" in p], problems
    assert all("[claim holdout-sizes]" in p for p in problems), problems


def test_history_is_pinned_to_git():
    # a Correction's figures are as its commit measured them: no live source, no rewrite
    for cid in ("corr7-latency", "corr9", "corr11", "v3md-edge-err"):
        c = next(c for c in claims.CLAIMS if c.id == cid)
        for s in c.sources:
            assert s.kind == "git" or s.body.endswith(("c7fd0f5", "before")) \
                or s.body == "=edge_err quarter excess %", (cid, s.spec)
            assert not s.timing, (cid, s.spec)


# --- the table's loader ------------------------------------------------------------------------
GOOD_ENTRY = """
[[claim]]
id = "v3-ms"
phrase = "against {} ms for v3"
sources = ["cv_v3_hard:latency_ms"]
"""
GOOD_UNTRACKED = """
[[untracked]]
snippet = "the original project's remaining 1.9 mm"
reason = "the original project's published figure"
"""
# (what the table holds, the error's text after "claims.toml: ")
BAD_TABLES = [
    (GOOD_ENTRY + 'colour = "red"\n', "claim 'v3-ms': unknown key 'colour'"),
    (GOOD_ENTRY.replace("sources", "source"), "claim 'v3-ms': unknown key 'source'"),
    (GOOD_ENTRY + GOOD_ENTRY, "claim 'v3-ms': duplicate id"),
    (GOOD_ENTRY.replace("against {} ms", "against {} / {} ms"),
     "claim 'v3-ms': marks 2 numbers but names 1 sources"),
    (GOOD_ENTRY.replace("against {} ms", "against 2.7 ms"),
     "claim 'v3-ms': marks 0 numbers but names 1 sources"),
    (GOOD_ENTRY + 'kind = "rough"\n', "claim 'v3-ms': unknown kind 'rough'"),
    (GOOD_ENTRY.replace("cv_v3_hard:latency_ms", "=no such figure"),
     "claim 'v3-ms': unknown derived figure 'no such figure'"),
    (GOOD_ENTRY.replace("cv_v3_hard:latency_ms", "git:0000000:runs/x/metrics.json:n"),
     "claim 'v3-ms': 0000000:runs/x/metrics.json is not in SUPERSEDED"),
    (GOOD_ENTRY.replace("cv_v3_hard:latency_ms", "data/x.json:n"),
     "claim 'v3-ms': source 'data/x.json:n': a file source is under runs/ or out/"),
    (GOOD_ENTRY.replace('sources = ["cv_v3_hard:latency_ms"]', 'sources = "cv_v3_hard:n"'),
     "claim 'v3-ms': 'sources' must be a list"),
    (GOOD_ENTRY.replace('id = "v3-ms"\n', ""), "claim #1: no 'id'"),
    (GOOD_ENTRY.replace("against {} ms", "against {}} ms"), "claim 'v3-ms': a stray brace"),
    (GOOD_ENTRY.replace("against {} ms", "against {7.5} ms"),
     "claim 'v3-ms': its phrase writes {7.5}: a mark is {}"),
    ("[shorthands]\nRB = 'x'\n" + GOOD_ENTRY, "unknown key 'shorthands'"),
    (GOOD_ENTRY + GOOD_UNTRACKED + GOOD_UNTRACKED, "untracked #2: duplicate snippet"),
    (GOOD_ENTRY + GOOD_UNTRACKED.replace("reason", "why"), "untracked #1: unknown key 'why'"),
    (GOOD_ENTRY + "[[claim]\n", "not valid TOML"),
]


@pytest.mark.parametrize("text, error", BAD_TABLES, ids=[e for _, e in BAD_TABLES])
def test_bad_table_is_a_one_line_error_naming_the_entry(tmp_path, text, error):
    p = tmp_path / "claims.toml"
    p.write_text(text)
    with pytest.raises(claims.UserError) as e:
        claims.load_table(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: {error}"), msg
    assert "\n" not in msg, msg


def test_a_mark_holds_no_number():
    # the number lives in the doc alone: an entry cannot go on quoting a figure the doc no
    # longer says (`{7.5} ms for v3` passed beside a README reading 2.7 ms, because the value
    # in the braces was never read); every mark of the tracked table is empty
    with pytest.raises(claims.UserError, match=r"^claims: claim x: its phrase writes \{7\.5\}"):
        claims.Claim("x", "against {7.5} ms for v3", "cv_v3_hard:latency_ms")
    assert all(mark == "" for c in claims.CLAIMS for mark in c.parts[1::2])
    assert sum(len(c.parts) // 2 for c in claims.CLAIMS) > 500


def test_good_table_loads(tmp_path):
    p = tmp_path / "claims.toml"
    p.write_text(GOOD_ENTRY + GOOD_UNTRACKED)
    (c,), untracked = claims.load_table(p)
    assert (c.id, c.kind, [s.spec for s in c.sources]) == \
        ("v3-ms", "timing", ["cv_v3_hard:latency_ms"])
    assert untracked == [("the original project's remaining 1.9 mm",
                          "the original project's published figure")]


def test_tracked_table_loads():
    cs, untracked = claims.load_table(claims.TABLE)
    assert len({c.id for c in cs}) == len(cs) > 200 and len(untracked) > 50
    assert [c.id for c in cs] == [c.id for c in claims.CLAIMS]


def test_bad_table_from_the_command_line_exits_2_with_one_line(tmp_path):
    p = tmp_path / "claims.toml"
    p.write_text(GOOD_ENTRY + GOOD_ENTRY)
    r = run_script("-m", "tools.claims", "--table", p, check=False)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr == f"error: {p}: claim 'v3-ms': duplicate id\n", r.stderr
