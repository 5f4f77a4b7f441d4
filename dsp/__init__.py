"""dsp — streaming signal-processing blocks that know nothing about Coriolis meters.

Modules
-------
filters
    Butterworth low-pass design (:func:`~dsp.filters.lowpass_sos`), its response, streaming
    :class:`~dsp.filters.SosFilter`, step rise time.
demod
    :class:`~dsp.demod.PhaseDemodulator` (I/Q mix + low-pass + decimation + Eq 11 in one numba
    kernel) and its numpy/scipy :func:`~dsp.demod.reference_chain`.
blocks
    :class:`~dsp.blocks.Nco`, :class:`~dsp.blocks.PIController`, :class:`~dsp.blocks.OnePole`
    and their scalar numba step functions (for use inside other kernels).
generators
    Seeded, split-invariant excitation: band-limited white noise, PSD-shaped noise, multisine,
    exponential sweep (Eq 15).
spectra
    Welch PSD, band integrals / RMS / cumulative RMS, PSD interpolation.
octave
    One-third-octave bands (IEC 61260-1, base 10), band RMS ↔ PSD, velocity ↔ acceleration.
transmissibility
    |T(f)| along a sweep (§3.2, Fig 8), H1 estimate with coherence, noise-floor mask.

Nothing here imports :mod:`vmeter`; bad arguments raise :class:`ValueError`.
"""
