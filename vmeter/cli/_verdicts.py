"""How the commands print a figure with its interval, a figure that cannot be told, and the
findings (warnings with codes) of an answer; ``--strict`` turns any finding into exit code 3."""

from __future__ import annotations

#: Exit code of an answer with findings under ``--strict``.
STRICT_EXIT = 3


def strict_flag(p) -> None:
    """Add ``--strict`` to a command's parser."""
    p.add_argument("--strict", action="store_true",
                   help="exit with code 3 when the answer carries any warning")


def with_ci(value, ci, scale: float = 1.0, unit: str = "", digits: int = 3,
            reason: str | None = None) -> str:
    """``3.78 mrad (3.61–3.95, 95 %)``, ``3.78 mrad`` without an interval, or the reason."""
    if value is None:
        return f"cannot be told from this log: {reason}" if reason else "cannot be told"
    u = f" {unit}" if unit else ""
    text = f"{value * scale:.{digits}g}{u}"
    if ci is not None and all(c is not None for c in ci):
        text += f" ({ci[0] * scale:.{digits}g}–{ci[1] * scale:.{digits}g}, 95 %)"
    return text


def reason_for(findings, figure: str = "sigma_dphi") -> str | None:
    """The message of the first finding that makes ``figure`` unknowable."""
    for f in findings:
        if figure in getattr(f, "blocks", ()):
            return f.message
    return None


def print_findings(findings, indent: str = "  ") -> None:
    """One line per finding: ``warning [code]: message``."""
    seen = set()
    for f in findings:
        key = (f.code, f.message)
        if key not in seen:
            seen.add(key)
            print(f"{indent}warning [{f.code}]: {f.message}")


def all_findings(report: dict) -> list:
    """Every finding of a site/analyze report: its own, its designs' and (``site --mount``)
    those of each design on the isolator."""
    out = list(report.get("warnings") or [])
    for d in report.get("designs") or []:
        out += list(d.get("warnings") or [])
        out += list((d.get("isolated") or {}).get("warnings") or [])
    return out


def exit_code(args, findings) -> int:
    """0, or :data:`STRICT_EXIT` under ``--strict`` when there is any finding."""
    return STRICT_EXIT if getattr(args, "strict", False) and findings else 0
