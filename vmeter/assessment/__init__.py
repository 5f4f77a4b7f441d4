"""What a floor log or a meter's log can tell, and how well: the validity checks and the 95 %
intervals that every figure of ``site``, ``analyze`` and the studies carries.

* :mod:`~vmeter.assessment.findings` — the warning codes and their messages;
* :mod:`~vmeter.assessment.intervals` — chi-square intervals of a Welch-weighted sum (σ_Δφ of
  Eq 16 from a recorded PSD) and of a time-domain mean square (the measured RMS Δφ);
* :mod:`~vmeter.assessment.error_band` — the band of a design that carries its error, and the
  frequency resolution that band needs;
* :mod:`~vmeter.assessment.floor_log` — one floor log (one axis of a recorded casing
  acceleration) turned into its PSD, its RMS without the mean, its VC class and, per design,
  σ_Δφ with its interval: the one function ``site``, ``analyze`` and ``study`` use.
"""
