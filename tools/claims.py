"""Every number in the docs' prose, tied to the one source the sentence means.

The engine: it reads the claims table (tools/claims.toml), finds each phrase in the docs and
checks each of its numbers against the source the entry names. The table is data; the
formulas its sources name are code, in tools/claim_sources.py.

A `[[claim]]` entry of the table holds an `id`, a `phrase` as it reads in the docs with each
checked number marked `{}` (`reaches **{} mm median**`), `sources` (one source string per
mark, in order) and, when the claim is not exact, a `kind`. A source string is:

  * `run:key.path` - runs/<run>/metrics.json (`run/onnx:` for runs/<run>/onnx_report.json);
    `out/x.json:key.path` - a tracked analysis; a key path walks nested dicts by `.` (keys
    that hold a dot themselves are matched whole) and lists by index;
  * `=name`        - a DERIVED figure: a small formula over the tracked JSON (ratios,
    percentages, differences, counts, MACs counted from model.py);
  * `git:COMMIT:path:key.path` - a tracked file as an earlier commit held it (the "before"
    side of a Corrections entry, one of SUPERSEDED; a commit git cannot read is a problem,
    never a pass);
  * `K:name`       - a definition computed from code (scene and projection constants from
    common.py, the tolerances, the methods' settings);
  * `step:name`    - a measured step time from out/step_times.json (the `steps` entry of
    that name, or a top-level field such as `reproduce_no_train_s`);
  * `V:package`    - a version as requirements.txt pins it (else as the runs' env records it).
A trailing ` *100` or ` /60` scales the value (percent, minutes). A trailing ` ==` makes the
number an exact count: the source must equal the written number itself, not merely round to
it (an "every ... (100 %)" fails on one miss in 2 000, where rounding would pass 99.95 %).
Several sources joined by ` & ` are all checked against the one written number (a sentence
saying "2 000 images per regime" or "on both hard and easy" asserts each of them). Every
source string in the table is written out in full (no shorthand for the long key paths): an
entry is then exactly what Source parses and what a problem line prints, and a search for a
file or key finds every claim that reads it.

A claim's kind is "exact" (the written number must equal its source rounded as written:
sign, decimals, thousands written "2 000", exponent), "timing" (the same, but its source is
a measured time or throughput, so `--write` may rewrite it; the kind of a claim with a
timing source when the entry names none) or "estimate" (a "~N min" for the reader: passes
within 1.5x of its measured source either way; `--write` rewrites it).
The `[[untracked]]` entries (UNTRACKED: `snippet`, `reason`) list the few numbers no tracked
file holds (the original project's published figures, targets set before the work, the review's
own count, literature references), each with its reason; each snippet must still be in the docs.
A time in the docs is never UNTRACKED: it is tied to a measured source or it is not written.
A mark is empty, and a phrase whose braces hold anything is rejected. Phrases once carried
their numbers (`{7.5} ms for v3`), but the check turns each mark into a number pattern and
never read what was inside it: 24 of 216 entries went on quoting figures the docs no longer
said (re-measured and rewritten by `--write`, or re-made runs) and still passed. With empty
marks the number lives in one place, the doc, and its value in the source the entry names,
so an entry cannot go stale. Checking each brace value against the doc instead (and
rewriting both with `--write`) would keep a second copy of every number in step, to learn
nothing the doc's own copy does not already get checked for.
load_table() rejects, as one line naming the entry (exit status 2 from the command line), an
unknown key or table, a missing or mistyped field, a duplicate id or snippet, an unknown kind
or source, and a phrase whose marks do not match its sources one for one.

The check reads every doc of DOCS that exists (README.md, FINDINGS.md, CORRECTIONS.md and
the pages under docs/: a phrase is found in whichever doc holds it), locates each phrase
whitespace-insensitively (line breaks anywhere), compares each captured number, and then
requires every other number of the prose (outside generated blocks, code, link targets, list
and step-table numbering, single-digit counts) to lie inside a claimed number or an
UNTRACKED snippet.

Reads  tools/claims.toml, the docs of DOCS (when present),
       and what the sources name (tools/claim_sources.py): runs/*/metrics.json,
       runs/*/onnx_report.json, out/*.json (out/step_times.json for the estimates), the
       SUPERSEDED files through `git show`, runs/*/final.pt (the MAC count's model args)
Writes only with --write: the docs, in place (temporary name, then renamed), changing only
       the numbers of timing and estimate claims.

    python -m tools.claims            # or --check: print every problem, exit 1 if any
    python -m tools.claims --write    # rewrite timing and estimate numbers from the current JSON
    python -m tools.claims --table other.toml   # check against another table
"""
import argparse
import json
import re
import sys
import tomllib
from pathlib import Path

if not __package__:   # run as a file (python tools/claims.py): import from the repo root, not tools/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import OUT_DIR, ROOT, RUNS_DIR, UserError  # noqa: E402
from infra.files import write_text_atomic  # noqa: E402
from infra.processes import run_main  # noqa: E402
from tools.claim_sources import CONSTANTS, DERIVED, SUPERSEDED, git_json, version, walk  # noqa: E402

DOCS = ("README.md", "FINDINGS.md", "CORRECTIONS.md", "docs/v3.md", "docs/predict.md",
        "docs/reproduce.md", "docs/extending.md", "docs/cluster.md")
TABLE = Path(__file__).resolve().with_name("claims.toml")
KINDS = ("exact", "timing", "estimate")
ESTIMATE_FACTOR = 1.5          # an estimate passes within this factor of its source


# --- the tracked JSON ------------------------------------------------------------------------
class Tracked:
    """The tracked files under one runs dir and one out dir (temp copies in the tests), read
    once each; paths are named as in the repo (runs/..., out/...)."""

    def __init__(self, runs_dir=RUNS_DIR, out_dir=OUT_DIR):
        self.runs_dir, self.out_dir = Path(runs_dir), Path(out_dir)
        self._cache = {}

    def file(self, path):
        if path not in self._cache:
            top, _, rest = path.partition("/")
            base = {"runs": self.runs_dir, "out": self.out_dir}.get(top)
            if base is None:
                raise UserError(f"claims: source file {path!r} is neither under runs/ nor out/")
            p = base / rest
            try:
                self._cache[path] = json.loads(p.read_text())
            except (OSError, ValueError) as e:
                raise UserError(f"cannot read {path} ({e}): rerun the step that wrote it")
        return self._cache[path]

    def metric(self, run, key):
        return walk(self.file(f"runs/{run}/metrics.json"), key)

    def onnx(self, run, key):
        return walk(self.file(f"runs/{run}/onnx_report.json"), key)


# --- sources ---------------------------------------------------------------------------------
_TIMING_KEY = re.compile(r"latency|_ms\b|_ms\.|img_per_s|wall|ratio_to_seed|runtime_s")


class Source:
    """One marked number's source, parsed from its spec string (a spec that names no known
    figure, constant, commit or file is a UserError)."""

    def __init__(self, spec):
        self.spec = spec
        self.subs = None
        if " & " in spec:                       # several sources for one written number
            self.subs = [Source(p) for p in spec.split(" & ")]
            self.kind, self.timing, self.exact = "all", any(s.timing for s in self.subs), False
            self.body, self.scale = spec, 1.0
            return
        m = re.fullmatch(r"(.*?)\s*(?:([*/])\s*(\d+(?:\.\d+)?))?\s*(==)?", spec.strip())
        body, op, k, eq = m.groups()
        self.exact = bool(eq)
        self.scale = 1.0 if not op else (float(k) if op == "*" else 1.0 / float(k))
        self.body = body
        if body.startswith("="):
            if body[1:] not in DERIVED:
                raise UserError(f"unknown derived figure {body[1:]!r}")
            self.kind, self.timing = "derived", DERIVED[body[1:]][1]
        elif body.startswith("K:"):
            if body[2:] not in CONSTANTS:
                raise UserError(f"unknown constant {body[2:]!r}")
            self.kind, self.timing = "constant", False
        elif body.startswith("git:"):
            if body.count(":") < 3:
                raise UserError(f"source {spec!r}: a git source reads git:COMMIT:path:key")
            _, commit, path, key = body.split(":", 3)
            if (commit, path) not in SUPERSEDED:
                raise UserError(f"{commit}:{path} is not in SUPERSEDED")
            self.kind, self.timing, self.commit, self.path, self.key = \
                "git", False, commit, path, key
        elif body.startswith("V:"):
            self.kind, self.timing, self.key = "version", False, body[2:]
        elif body.startswith("step:"):
            self.kind, self.timing, self.path, self.key = \
                "step", True, "out/step_times.json", body[5:]
        else:
            path, _, key = body.partition(":")
            if "/" not in path or path.endswith("/onnx"):
                run = path[:-5] if path.endswith("/onnx") else path
                path = f"runs/{run}/{'onnx_report' if path.endswith('/onnx') else 'metrics'}.json"
            elif not path.startswith(("runs/", "out/")):
                raise UserError(f"source {spec!r}: a file source is under runs/ or out/")
            self.kind, self.path, self.key = "json", path, key
            self.timing = bool(_TIMING_KEY.search(key)) or "onnx_latency" in path \
                or "train_speed" in path

    def value(self, T):
        if self.kind == "all":
            return [s.value(T) for s in self.subs]
        if self.kind == "derived":
            v = DERIVED[self.body[1:]][0](T)
        elif self.kind == "constant":
            v = CONSTANTS[self.body[2:]]()
        elif self.kind == "git":
            v = walk(git_json(self.commit, self.path), self.key)
        elif self.kind == "version":
            return version(T, self.key)
        elif self.kind == "step":
            d = T.file(self.path)
            v = d[self.key] if self.key in d else d["steps"][self.key]
        else:
            v = walk(T.file(self.path), self.key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise KeyError(f"{self.spec} is not a number ({v!r})")
        return float(v) * self.scale

    def regex(self):
        return r"(\d+(?:\.\d+)+)" if self.kind == "version" else f"({NUMBER})"

    def checks(self, v):
        """[(source, value)] the written number is compared with: one, or each of an `&`."""
        return list(zip(self.subs, v)) if self.kind == "all" else [(self, v)]

    def describe(self, v):
        if self.kind == "version":
            return f"version of {self.key} = {v}"
        if self.kind == "derived":
            what = f"derived {self.body[1:]!r}"
        elif self.kind == "constant":
            what = f"constant {self.body[2:]!r}"
        elif self.kind == "git":
            what = f"{self.commit}:{self.path} {self.key}"
        else:
            what = f"{self.path} {self.key}"
        if self.scale != 1:
            what += f" {'*' if self.scale > 1 else '/'}{self.scale if self.scale > 1 else 1 / self.scale:g}"
        return f"{what} = {v:.4g}" + (", exactly" if self.exact else "")


class Claim:
    """One table entry: its phrase compiled to a pattern that captures one number per mark.
    A malformed entry is a UserError starting with `where` (default "claims: claim <id>")."""

    def __init__(self, cid, phrase, *specs, kind=None, where=None):
        where = where or f"claims: claim {cid}"
        try:
            self.sources = [Source(s) for s in specs]
        except UserError as e:
            raise UserError(f"{where}: {e}") from None
        self.id, self.phrase = cid, phrase
        self.parts = re.split(r"\{([^{}]*)\}", phrase)     # literal, number, literal, ...
        n = len(self.parts) // 2
        if n != len(self.sources):
            raise UserError(f"{where}: marks {n} numbers but names {len(self.sources)} sources")
        if any(c in p for p in self.parts[::2] for c in "{}"):
            raise UserError(f"{where}: a stray brace in its phrase (a mark is a pair, {{}})")
        held = [p for p in self.parts[1::2] if p]
        if held:
            raise UserError(f"{where}: its phrase writes {{{held[0]}}}: a mark is {{}}, the "
                            f"number lives in the doc alone")
        if kind is not None and kind not in KINDS:
            raise UserError(f"{where}: unknown kind {kind!r} (known: {', '.join(KINDS)})")
        self.kind = kind or ("timing" if any(s.timing for s in self.sources) else "exact")
        self.pattern = re.compile(_phrase_regex(self.parts, self.sources))


NUMBER = r"[+\-−]?(?:\d{1,3}(?: \d{3})+(?!\d|\.\d)|\d+(?:\.\d+)?)(?:e[\-−]?\d+)?"


def _literal(s):
    words = s.split()
    pat = r"\s+".join(re.escape(w) for w in words)
    if words and s[:1].isspace():
        pat = r"\s+" + pat
    if words and s[-1:].isspace():
        pat += r"\s+"
    if not words and s:
        pat = r"\s+"
    return pat


def _phrase_regex(parts, sources):
    out = []
    for i, p in enumerate(parts):
        out.append(_literal(p) if i % 2 == 0 else sources[i // 2].regex())
    pat = "".join(out)
    # a phrase that starts or ends on a number must not cut a longer number in two
    if parts[0] == "":
        pat = r"(?<![\w.])" + pat
    if parts[-1] == "":
        pat += r"(?![\d])"
    return pat


# --- formatting ------------------------------------------------------------------------------
def written_as(token, v):
    """v formatted the way token is written: its decimals, its sign (only if it has one),
    its thousands grouping and exponent."""
    t = " ".join(token.split())
    sign = t[0] if t[0] in "+-−" else ""
    body = t[len(sign):]
    if "e" in body:
        mant, _ = body.split("e")
        d = len(mant.split(".")[1]) if "." in mant else 0
        m, e = f"{abs(v):.{d}e}".split("e")
        minus = "−" if "−" in body else "-"
        s = f"{m}e{minus if int(e) < 0 else ''}{abs(int(e))}"
    else:
        d = len(body.split(".")[1]) if "." in body else 0
        s = f"{abs(v):.{d}f}"
        if " " in body:
            ip, _, fp = s.partition(".")
            ip = f"{int(ip):,}".replace(",", " ")
            s = ip + ("." + fp if fp else "")
    if sign:
        neg = v < 0 and float(s.replace(" ", "").replace("−", "-")) != 0
        s = (("−" if sign == "+" else sign) if neg else "+") + s
    return s


def estimate_as(token, v):
    """An estimate rewritten from its source: the written precision, but never 0."""
    s = written_as(token, v)
    d = len(token.split(".")[1]) if "." in token else 0
    while float(s) == 0 and v > 0 and d < 3:
        d += 1
        s = f"{v:.{d}f}"
    return s


def _value(token):
    return float(token.replace(" ", "").replace("−", "-"))


def number_ok(kind, token, v):
    if isinstance(v, str):                       # a version: as pinned, or a prefix of it
        v = v.split("+")[0]                      # 2.13.0+cpu is torch 2.13.0
        return token == v or v.startswith(token + ".")
    if kind == "estimate":
        w = _value(token)
        return w > 0 and v > 0 and max(w / v, v / w) <= ESTIMATE_FACTOR
    return written_as(token, v) == " ".join(token.split())


# --- the prose -------------------------------------------------------------------------------
_NUM = re.compile(r"(?<![\w.\-−+])([+\-−]?)(\d{1,3}(?: \d{3})+(?!\d|\.\d)|\d+(?:\.\d+)*)"
                  r"(e[\-−]?\d+)?(?![\w])(\s?×(?!\d)|\s?%)?")


def prose(text):
    """The doc with everything that is not prose blanked out (same length, so offsets into
    it still point into the original)."""
    def blank(m):
        return re.sub(r"[^\n]", " ", m.group(0))
    text = re.sub(r"<!-- (\w+):begin -->.*?<!-- \1:end -->", blank, text, flags=re.S)
    text = re.sub(r"```.*?```", blank, text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", blank, text)
    text = re.sub(r"\]\([^)\n]*\)", blank, text)                   # link / image targets
    text = re.sub(r"(?m)^(\s*)\d+\.(?= )", lambda m: m.group(1) + " " * (len(m.group(0))
                                                                         - len(m.group(1))), text)
    text = re.sub(r"(?m)^\| *[\d✓]+[a-z]? *\|", blank, text)      # step-table numbering
    return text


def prose_numbers(text):
    """[(token as written, start, end)] for every number in the prose, single-digit counts
    ("8 worst images", "2 cores", "step 3") left out."""
    out = []
    for m in _NUM.finditer(prose(text)):
        sign, digits, exp, suffix = m.groups()
        if re.fullmatch(r"\d", digits) and not exp and not suffix:
            continue
        out.append((m.group(0).strip(), m.start(2), m.end(3) if exp else m.end(2)))
    return out


# --- the check -------------------------------------------------------------------------------
def read_docs(docs_dir=ROOT):
    """{name: text} for every doc of DOCS present under docs_dir."""
    docs = {}
    for name in DOCS:
        p = Path(docs_dir) / name
        if p.exists():
            docs[name] = p.read_text()
    if "README.md" not in docs:
        raise UserError(f"{Path(docs_dir) / 'README.md'} not found")
    return docs


def _line(text, at):
    return text.count("\n", 0, at) + 1


def evaluate(docs, T, claims=None, untracked=None):
    """(problems, fixes): every problem line, and for every captured number of a timing or
    estimate claim (doc, start, end, new token)."""
    claims = table()[0] if claims is None else claims
    untracked = table()[1] if untracked is None else untracked
    problems, fixes = [], []
    covered = {name: [] for name in docs}
    for c in claims:
        try:
            values = [s.value(T) for s in c.sources]
        except LookupError as e:
            if isinstance(e, KeyError) or not str(e):
                raise UserError(f"claims: claim {c.id} cannot be computed from the tracked "
                                f"files ({type(e).__name__}: {e}): fix its source or the runs")
            problems.append(f"claim {c.id}: source cannot be read from git ({e}); a shallow "
                            f"clone?")
            continue
        except ZeroDivisionError as e:
            raise UserError(f"claims: claim {c.id} cannot be computed ({e})")
        found = False
        for name, text in docs.items():
            for m in c.pattern.finditer(text):
                found = True
                for i, (group, gv) in enumerate(zip(c.sources, values)):
                    tok, a, b = m.group(i + 1), m.start(i + 1), m.end(i + 1)
                    covered[name].append((a, b))
                    for j, (src, v) in enumerate(group.checks(gv)):
                        want = (v if isinstance(v, str) else estimate_as(tok, v)
                                if c.kind == "estimate" else written_as(tok, v))
                        # only the numbers whose own source is a measured time move: a timing
                        # claim may also quote accuracy or an earlier commit's figure (one
                        # rewrite per number: its first source's)
                        if (c.kind == "estimate" or src.timing) and j == 0:
                            fixes.append((name, a, b, want))
                        if src.exact and not isinstance(v, str) and \
                                abs(_value(tok) - v) > 1e-9 * max(1.0, abs(v)):
                            problems.append(f"{name} line {_line(text, a)}: {tok} is not exactly "
                                            f"{src.describe(v)} [claim {c.id}]")
                        elif not number_ok(c.kind, tok, v):
                            how = (f" (an estimate: within {ESTIMATE_FACTOR}x)"
                                   if c.kind == "estimate" else "")
                            problems.append(f"{name} line {_line(text, a)}: {tok} should read "
                                            f"{want}{how} ({src.describe(v)}) [claim {c.id}]")
        if not found:
            problems.append(f"claim {c.id} not found in {', '.join(docs)}: {c.phrase[:70]!r}")
    for snippet, _why in untracked:
        pat = r"\s+".join(re.escape(w) for w in snippet.split())
        hits = [(name, m.start(), m.end()) for name, text in docs.items()
                for m in re.finditer(pat, text)]
        if not hits:
            problems.append(f"UNTRACKED entry no longer in the docs: {snippet[:60]!r}")
        for name, a, b in hits:
            covered[name].append((a, b))
    for name, text in docs.items():
        spans = covered[name]
        for tok, a, b in prose_numbers(text):
            if any(s <= a and b <= e for s, e in spans):
                continue
            ctx = " ".join(text[max(0, a - 30):b + 30].split())
            problems.append(f"{name} line {_line(text, a)}: {tok} has no source ({ctx!r})")
    return problems, fixes


def check(docs_dir=ROOT, runs_dir=RUNS_DIR, out_dir=OUT_DIR, table_path=TABLE):
    """Every problem of the docs under docs_dir against the tracked files."""
    return evaluate(read_docs(docs_dir), Tracked(runs_dir, out_dir), *table(table_path))[0]


def write(docs_dir=ROOT, runs_dir=RUNS_DIR, out_dir=OUT_DIR, table_path=TABLE):
    """Rewrite the numbers of timing and estimate claims from the current files; every other
    byte of the docs is kept. Returns [(doc, old token, new token)] for what changed."""
    docs = read_docs(docs_dir)
    _, fixes = evaluate(docs, Tracked(runs_dir, out_dir), *table(table_path))
    changed = []
    for name, text in docs.items():
        new = text
        for _, a, b, want in sorted((f for f in fixes if f[0] == name), key=lambda f: -f[1]):
            if " ".join(new[a:b].split()) != want:
                changed.append((name, new[a:b], want))
                new = new[:a] + want + new[b:]
        if new != text:
            write_text_atomic(Path(docs_dir) / name, new)
    return changed


# --- the table -------------------------------------------------------------------------------
CLAIM_KEYS = {"id": str, "phrase": str, "sources": list, "kind": str}
UNTRACKED_KEYS = {"snippet": str, "reason": str}


def _show(path):
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def _fields(entry, keys, what):
    """entry has every key of keys, of its type (kind alone may be left out), and no other."""
    if not isinstance(entry, dict):
        raise UserError(f"{what}: not a table of keys")
    for k in entry:
        if k not in keys:
            raise UserError(f"{what}: unknown key {k!r} (known: {', '.join(keys)})")
    for k, typ in keys.items():
        if k not in entry and k != "kind":
            raise UserError(f"{what}: no {k!r}")
        if k in entry and not isinstance(entry[k], typ):
            raise UserError(f"{what}: {k!r} must be a {typ.__name__}")


def load_table(path=TABLE):
    """(claims, untracked) read from the TOML table at path: [Claim], [(snippet, reason)].
    Anything malformed is a one-line UserError naming the file and the entry."""
    name = _show(path)
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as e:
        raise UserError(f"{name}: cannot read the claims table ({e.strerror})")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{name}: not valid TOML ({e})")
    for k, v in data.items():
        if k not in ("claim", "untracked"):
            raise UserError(f"{name}: unknown key {k!r} (known: [[claim]], [[untracked]])")
        if not isinstance(v, list):
            raise UserError(f"{name}: {k!r} must be an array of tables, [[{k}]]")
    claims, ids = [], set()
    for i, e in enumerate(data.get("claim", []), 1):
        cid = e.get("id") if isinstance(e, dict) else None
        what = f"{name}: claim {cid!r}" if isinstance(cid, str) else f"{name}: claim #{i}"
        _fields(e, CLAIM_KEYS, what)
        if not all(isinstance(s, str) for s in e["sources"]):
            raise UserError(f"{what}: every source must be a string")
        if cid in ids:
            raise UserError(f"{what}: duplicate id")
        ids.add(cid)
        claims.append(Claim(cid, e["phrase"], *e["sources"], kind=e.get("kind"), where=what))
    untracked, snippets = [], set()
    for i, e in enumerate(data.get("untracked", []), 1):
        what = f"{name}: untracked #{i}"
        _fields(e, UNTRACKED_KEYS, what)
        if e["snippet"] in snippets:
            raise UserError(f"{what}: duplicate snippet {e['snippet'][:40]!r}")
        snippets.add(e["snippet"])
        untracked.append((e["snippet"], e["reason"]))
    return claims, untracked


_TABLES = {}


def table(path=TABLE):
    """load_table(path), read once per path."""
    key = Path(path).resolve()
    if key not in _TABLES:
        _TABLES[key] = load_table(key)
    return _TABLES[key]


def __getattr__(name):
    """CLAIMS and UNTRACKED: the default table's entries, read on first use (so that a bad
    table is the command's one-line error, not an import-time traceback)."""
    if name in ("CLAIMS", "UNTRACKED"):
        return table()[name == "UNTRACKED"]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --- main ------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="list every problem (the default)")
    ap.add_argument("--write", action="store_true",
                    help="rewrite timing and estimate numbers from the current JSON")
    ap.add_argument("--docs", type=Path, default=ROOT, help="folder of the docs (default: repo)")
    ap.add_argument("--runs", type=Path, default=RUNS_DIR, help="runs root (default runs/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR, help="output dir (default out/)")
    ap.add_argument("--table", type=Path, default=TABLE,
                    help="the claims table (default tools/claims.toml)")
    args = ap.parse_args(argv)
    claims, untracked = table(args.table)
    if args.write:
        for name, old, new in write(args.docs, args.runs, args.out, args.table):
            print(f"{name}: {old} -> {new}")
    problems = check(args.docs, args.runs, args.out, args.table)
    for p in problems:
        print(p)
    print(f"claims: {len(claims)} claims, {len(untracked)} untracked snippets, "
          f"{len(problems)} problems")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    run_main(main)

