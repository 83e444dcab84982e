"""Generated blocks of the docs: the text between a pair of marker lines, rewritten by the
step that computes it (report.py's results, the analyses' blocks in FINDINGS.md) while
everything around it is kept byte for byte; and read back by the checks that compare it.
"""
from pathlib import Path

from common import ROOT, UserError
from infra.files import write_text_atomic


def replace_block(text, block, where, begin, end):
    """Replace what lies between a pair of markers (the results, ablation, robustness and
    hold-out blocks each have their own); everything else is kept byte for byte."""
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise UserError(f"{where} needs exactly one `{begin}` followed by one `{end}` line "
                        f"(found {text.count(begin)} / {text.count(end)}): add them where the "
                        f"block belongs")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + begin + "\n" + block.strip("\n") + "\n" + end + tail


def write_readme_block(block, begin, end, path=None):
    """Rewrite one generated block of a doc (default ROOT/README.md; FINDINGS.md holds the
    ablation, robustness and hold-out blocks) in place (temporary name, then renamed); a
    missing doc or missing markers are a UserError."""
    path = Path(path or ROOT / "README.md")
    if not path.exists():
        raise UserError(f"{path} not found: it holds the `{begin}` / `{end}` block")
    write_text_atomic(path, replace_block(path.read_text(), block, path.name, begin, end))


def marked_block(text, begin, end):
    """The text strictly between a pair of markers, stripped of surrounding newlines, or None."""
    if text.count(begin) != 1 or text.count(end) != 1:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")
