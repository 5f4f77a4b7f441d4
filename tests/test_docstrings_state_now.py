"""Docstrings and comments say what is true now: no timing figures of past runs and no
references to past work rounds, sessions or issues (the git log keeps the history; the
measured reasons live in docs/design/).

Only docstrings (a bare string statement, module, class, function or ``#:`` attribute) and
comments of vmeter/, dsp/ and tools/ are read, through :mod:`tokenize`; code, messages and
the benchmarks' printed figures are not.  The patterns are narrow so that units of physics (a
20 s measurement period, a 5 Hz low-pass, a sample interval in ns) and the benchmarks' targets
(``< 20 ms``) pass.
"""

import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: What a docstring or comment must not say, each with what it catches.
PATTERNS = {
    "a work round, session or issue": re.compile(r"\b(?:[Rr]ounds?|[Ss]essions?|[Ii]ssues?) \d+"),
    "a labelled past run": re.compile(r"\brun [A-Z]\b"),
    "the history notes": re.compile(r"docs/notes\.md"),
    "an approximate time": re.compile(r"[~≈]\s*\d+(?:\.\d+)?\s*(?:ns|µs|us|ms)\b"),
    "a time per item": re.compile(r"\d\s*(?:ns|µs|us|ms|s)\s*(?:/|per\s)\s*(?:sample|step|value|"
                                  r"call|message|block|model|\d)"),
    "a time measured here": re.compile(r"\d\s*(?:ns|µs|us|ms|s)\b,? (?:here|on this machine|of a "
                                       r"\d+ s (?:demo|run))"),
    "a time something took": re.compile(r"\b(?:took|takes|costs?|ran in|runs in)\s+(?:about\s+|"
                                        r"~\s*|≈\s*)?\d+(?:\.\d+)?\s*(?:ns|µs|us|ms|s)\b"),
    "an import time": re.compile(r"\d+(?:\.\d+)?\s*(?:ms|s) to import"),
    "a speed-up figure": re.compile(r"\d(?:\.\d+)?\s*[×x]\s*(?:real[ -]?time|slower|faster|"
                                    r"the\b)"),
}


def _docs_and_comments(path: Path):
    """(line, text) of each comment and docstring-like string statement of a Python file."""
    tokens = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
    starts = (tokenize.INDENT, tokenize.DEDENT, tokenize.NEWLINE, tokenize.NL)
    prev = None
    for tok in tokens:
        if tok.type == tokenize.COMMENT:
            yield tok.start[0], tok.string
        elif tok.type == tokenize.STRING and (prev is None or prev.type in starts):
            yield tok.start[0], tok.string
        if tok.type not in (tokenize.COMMENT, tokenize.NL):
            prev = tok


def _files():
    return [p for top in ("vmeter", "dsp", "tools") for p in sorted((ROOT / top).rglob("*.py"))]


def findings(paths, root: Path = ROOT) -> list[str]:
    out = []
    for path in paths:
        for line, text in _docs_and_comments(path):
            for what, pattern in PATTERNS.items():
                for m in pattern.finditer(text):
                    at = line + text[:m.start()].count("\n")
                    out.append(f"{path.relative_to(root)}:{at}: {what}: {m.group(0)!r}")
    return out


def test_docstrings_and_comments_state_what_is_true_now():
    found = findings(_files())
    assert not found, "\n".join(found)


@pytest.mark.parametrize("text, caught", [
    ('"""Builds in ~27 ms."""', True),
    ('"""14 µs per 40 000 values here."""', True),
    ("# a recorded 60 s run took 77 ms that way", True),
    ('"""(issue 11, see the notes)"""', True),
    ('"""Performance, round 6."""', True),
    ("# measured in run K", True),
    ("# (~1 s to import: only when needed)", True),
    ('"""About 2.5× the general loop."""', True),
    ('"""two FFTs of a period each: ~0.7 s here."""', True),
    ("# by strip through Python: ~0.5 s of a 60 s demo", True),
    ('"""(about 0.15 s per model)"""', True),
    ('"""One ≈ 20 s measurement period each; a 5 Hz low-pass."""', False),
    ('"""Sample times (int64 ns); ``eq16_10k_s`` < 20 ms."""', False),
    ("x = 'took 5 s'  # a message, not a docstring", False),
])
def test_the_patterns_catch_history_and_timings_not_physics(tmp_path, text, caught):
    path = tmp_path / "probe.py"
    path.write_text(text + "\n")
    assert bool(findings([path], tmp_path)) is caught, findings([path], tmp_path)
