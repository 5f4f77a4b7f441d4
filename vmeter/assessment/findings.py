"""Warnings with stable codes, attached to an answer (``--json``: ``warnings``).

A :class:`Finding` says why a figure is weaker than it looks, or why it is missing: a figure
the data cannot support is ``None`` and its finding is printed as "cannot be told from this
log: …".
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CODES", "Finding", "as_dicts", "cannot_tell"]

#: The codes a finding may carry, and what each means.
CODES = {
    "bandwidth": "the log does not cover the band that carries the design's error",
    "record_too_short": "the record is too short for the reading's low-pass or for any PSD",
    "resolution": "the record is too short to resolve the narrowest mode in the error band",
    "axis_missing": "the requested axis is not in the log",
    "unit_override": "a unit given on the command line contradicts the one the file stores",
    "implausible_drive": "the sensor signals hold no clear drive tone in the design's range",
    "clipped_input": "the signal sits at its extreme values: clipped at the sensor's range",
    "time_irregular": "the log's sample times are irregular: it was resampled",
    "drive_not_locked": "the meter's drive was not locked for part of the record",
    "invalid_samples": "some designs of a tolerance study are not valid meters (they count as failing)",
    "few_samples": "a tolerance study has too few valid samples for its P95 to mean much",
    "noise_floor": "the estimate lies below the reading's sensor noise: a run bounds it, not measures it",
}


@dataclass(frozen=True)
class Finding:
    """One warning: a stable ``code`` (a key of :data:`CODES`) and a one-line ``message``.

    ``blocks`` names the figure the finding makes unknowable (``"sigma_dphi"``, ``"vc_class"``,
    …), or is empty when the figure stands with a caveat.
    """

    code: str
    message: str
    blocks: tuple[str, ...] = ()

    def __post_init__(self):
        if self.code not in CODES:
            raise ValueError(f"unknown finding code {self.code!r}")

    def as_dict(self) -> dict:
        """``{"code": ..., "message": ...}`` (JSON)."""
        return {"code": self.code, "message": self.message}


def as_dicts(findings) -> list[dict]:
    """The findings as JSON objects, each code/message pair once, in order."""
    out, seen = [], set()
    for f in findings:
        key = (f.code, f.message)
        if key not in seen:
            seen.add(key)
            out.append(f.as_dict())
    return out


def cannot_tell(reason: str) -> str:
    """The text that stands where a number cannot: ``cannot be told from this log: reason``."""
    return f"cannot be told from this log: {reason}"
