"""The Python API of vmeter, for notebooks and scripts (re-exported by :mod:`vmeter`).

Each function hands its work to the one module that owns it: the design file to
:mod:`vmeter.model.design`, the frequency-domain model (S of Eq 12, T of Eq 14, σ_Δφ of Eq 16)
to :mod:`vmeter.frequency.transfer`, a time-domain run to :func:`vmeter.app.execute_run`,
recordings to :mod:`vmeter.io`, the offline analysis to :mod:`vmeter.offline`, a site's
assessment to :mod:`vmeter.studies.site`.  The command line calls the same modules, so
``vmeter modes --json`` and :class:`Model` give the same numbers.

Units are SI and named: ``mass_flow_kg_s``, ``f_hz``, ``duration_s``; a PSD is a pair of arrays
``(f_hz, psd)`` in (m/s²)²/Hz (or (rad/s²)²/Hz for a rotation axis).  Bad input raises
:class:`vmeter.errors.VmeterError` with one line that names the parameter in backquotes.

Heavy modules (numpy, scipy, numba, the model) are imported by the calls, not by
``import vmeter``.
"""

from __future__ import annotations

#: False at run time, True for a type checker: the names below serve the annotations only, so
#: ``import vmeter`` imports neither ``typing`` nor numpy.
TYPE_CHECKING = False
if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Sequence
    from pathlib import Path
    from typing import Any

    import numpy as np

    from vmeter.frequency.transfer import ModesAtFlow
    from vmeter.instrument.simulation import RunResult
    from vmeter.io.importer import ImportResult
    from vmeter.io.reader import Recording
    from vmeter.model.design import Design, Fluid
    from vmeter.model.modal import ModeInfo, ReducedModel

    PathLike = str | Path

__all__ = ["Model", "analyze", "import_file", "load_design", "open_recording", "run", "site"]


def load_design(path: PathLike | None = None, *, fluid: str | float | Fluid | None = None,
                mass_flow_kg_s: float | None = None) -> Design:
    """A meter design: a design TOML file, or the paper-like default meter.

    Parameters
    ----------
    path : str or Path, optional
        Design TOML (default: the paper-like meter shipped with vmeter).
    fluid : str or float, optional
        Replace the design's fluid: ``"air"``, ``"water"``, ``"none"`` or a density in kg/m³.
    mass_flow_kg_s : float, optional
        Replace the design's mass flow, kg/s.

    Returns
    -------
    vmeter.model.design.Design
        Frozen; ``dataclasses.replace`` makes variants.

    Raises
    ------
    vmeter.errors.DesignError
        A file that cannot describe a meter (one line naming the key).

    Examples
    --------
    >>> import vmeter
    >>> d = vmeter.load_design(fluid="water", mass_flow_kg_s=1e-4)
    >>> d.fluid.name, d.fluid.density_kg_m3, d.flow.mass_flow_kg_s
    ('water', 998.0, 0.0001)
    """
    from vmeter.model.design import load_design as load

    design = load(path)
    if fluid is not None:
        design = design.with_fluid(fluid)
    if mass_flow_kg_s is not None:
        design = design.with_flow(mass_flow_kg_s)
    return design


def _design(design: Design | PathLike | None) -> Design:
    from vmeter.model.design import Design

    return design if isinstance(design, Design) else load_design(design)


def _check_axis(axis: str) -> str:
    from vmeter.errors import InputDataError
    from vmeter.model.modal import AXES

    if axis not in AXES:
        raise InputDataError(f"`axis` {axis!r}: not a casing axis (one of {', '.join(AXES)})")
    return axis


def _check_compensation(compensate: str, youngs_error_rel: float, kinds: tuple[str, ...]) -> float:
    from vmeter.errors import InputDataError, check_relative_error

    if compensate not in kinds:
        raise InputDataError(f"`compensate` {compensate!r}: one of {', '.join(map(repr, kinds))}")
    e = check_relative_error(youngs_error_rel)
    if e and compensate == "off":  # (it would be ignored)
        raise InputDataError("`youngs_error_rel`: needs a `compensate` other than 'off'")
    return e


class Model:
    """The frequency-domain model of a design at its mass flow (Eq 10 in modal coordinates).

    Parameters
    ----------
    design : Design or str or Path, optional
        A design (:func:`load_design`) or its TOML file (default: the default design).

    Attributes
    ----------
    design : Design
    reduced : vmeter.model.modal.ReducedModel
        The modal model the methods evaluate (built once per design and cached on disk).

    Examples
    --------
    >>> import numpy as np, vmeter
    >>> m = vmeter.Model(vmeter.load_design(fluid="water", mass_flow_kg_s=1e-4))
    >>> [round(mode.frequency_hz) for mode in m.modes[:4]]     # Fig 4, water-filled
    [40, 42, 83, 198]
    >>> f"f_act {m.actuation_frequency_hz():.2f} Hz, S {m.sensitivity():.4g} rad·s/kg"
    'f_act 82.79 Hz, S 86.97 rad·s/kg'
    >>> f, psd = np.linspace(10, 500, 4000), np.full(4000, 0.1 ** 2 / 490)  # 0.1 m/s² RMS
    >>> sigma = m.sigma_dphi(f, psd)                       # rad, Eq 16
    >>> f"{sigma * 1e3:.3g} mrad: {sigma / m.sensitivity() * 3.6e6:.3g} g/h RMS"
    '2.86 mrad: 118 g/h RMS'
    """

    def __init__(self, design: Design | PathLike | None = None):
        from vmeter.errors import DesignError
        from vmeter.model.cache import cached_model

        self.design = _design(design)
        try:
            self.reduced: ReducedModel = cached_model(self.design)
        except ValueError as exc:  # (also numpy's LinAlgError)
            raise DesignError(f"{self.design.name}: cannot build the model ({exc})") from None

    def __repr__(self) -> str:
        return (f"Model({self.design.name!r}, fluid {self.design.fluid.name!r}, "
                f"{self.mass_flow_kg_s:g} kg/s, {self.reduced.n_modes} modes)")

    @property
    def mass_flow_kg_s(self) -> float:
        """The design's mass flow Φ, kg/s: where the methods evaluate the model."""
        return float(self.design.flow.mass_flow_kg_s)

    @property
    def modes(self) -> tuple[ModeInfo, ...]:
        """The modes kept, at zero flow: index (1-based), frequency_hz, plane, symmetry, role."""
        return self.reduced.modes

    def modes_at_flow(self) -> ModesAtFlow:
        """Frequencies and damping of the modes at the design's flow (eigenvalues of Eq 10),
        and where the tube would lose stability (``onset``) below that flow."""
        from vmeter.frequency import transfer

        return transfer.modes_at_flow(self.reduced, self.mass_flow_kg_s)

    def actuation_frequency_hz(self) -> float:
        """The drive frequency: the actuation resonance ω₃ at the design's flow, Hz."""
        from vmeter.frequency import transfer

        return float(transfer.actuation_frequency_hz(self.reduced, self.mass_flow_kg_s))

    def sensitivity(self) -> float:
        """S of Eq 12, Δφ per mass flow, rad·s/kg: at the design's flow, or at 1 % of its
        nominal maximum when it has none.

        Raises
        ------
        vmeter.errors.DesignError
            When the tube holds no fluid (no Coriolis force: no S).
        """
        from vmeter.errors import DesignError
        from vmeter.frequency import transfer

        if self.reduced.fe.fluid_mass_per_m <= 0:
            raise DesignError(f"{self.design.name}: the tube holds no fluid: no sensitivity")
        return float(transfer.sensitivity(self.reduced, self.mass_flow_kg_s or None))

    def transmissibility(self, f_hz, axis: str = "ay", demod: bool = True) -> np.ndarray:
        """T_Δφ,a0 of Eq 14 at the frequencies ``f_hz``: complex, rad per m/s² (rad per rad/s²
        for a rotation axis); with ``demod``, after the phase demodulation and low-pass."""
        from vmeter.frequency import transfer

        return transfer.transmissibility(self.reduced, f_hz, _check_axis(axis), demod=demod,
                                         mass_flow_kg_s=self.mass_flow_kg_s)

    def sigma_dphi(self, f_hz, psd, axis: str = "ay", demod: bool = True) -> float:
        """σ_Δφ of Eq 16, rad: the RMS phase error an acceleration PSD along ``axis`` causes.

        Parameters
        ----------
        f_hz, psd : array_like
            The PSD's frequencies (increasing, Hz) and values ((m/s²)²/Hz); linear between.

        Raises
        ------
        vmeter.errors.InputDataError
            A PSD that is not one (lengths differ, frequencies not increasing, values < 0).
        """
        from vmeter.errors import InputDataError
        from vmeter.frequency import transfer

        _check_axis(axis)
        try:
            return transfer.sigma_dphi(self.reduced, f_hz, psd, axis, demod, self.mass_flow_kg_s)
        except ValueError as exc:
            raise InputDataError(f"`psd`: {exc}") from None

    def rise_time_s(self) -> float:
        """10–90 % rise time of the reading to a flow step, s: the tube's response to the
        flow through the design's demodulation filter (low-pass and notches), predicted in
        the frequency domain (:func:`vmeter.frequency.reading_response.reading_rise_time_s`,
        linearised at the flow :meth:`sensitivity` is taken at).

        Raises
        ------
        vmeter.errors.DesignError
            When the tube holds no fluid (no Coriolis force: the reading does not respond).
        """
        from vmeter.errors import DesignError
        from vmeter.frequency.reading_response import reading_rise_time_s

        if self.reduced.fe.fluid_mass_per_m <= 0:
            raise DesignError(f"{self.design.name}: the tube holds no fluid: no reading")
        return float(reading_rise_time_s(self.reduced, self.mass_flow_kg_s or None))


def run(design: Design | PathLike | None = None, duration_s: float = 10.0, *,
        psd: tuple[Any, Any] | PathLike | None = None, axis: str = "ay", seed: int = 0,
        record: PathLike | None = None, force: bool = False, compensate: str = "off",
        youngs_error_rel: float = 0.0) -> RunResult:
    """Run the virtual meter in the time domain, as ``vmeter run`` does.

    Parameters
    ----------
    design : Design or str or Path, optional
        The meter (default: the default design at its flow).
    duration_s : float
        Simulated time, s.
    psd : (f_hz, psd) or str or Path, optional
        Casing acceleration along ``axis``: a PSD as two arrays, or a PSD CSV file
        (``frequency_hz,psd``); default: a still casing.
    axis : str
        Casing axis of ``psd``: ``ax``, ``ay``, ``az``, ``rx``, ``ry``, ``rz``.
    seed : int
        Seed of the sensor noise and of the casing acceleration.
    record : str or Path, optional
        Write the full-rate MCAP recording there (default: no recording).
    force : bool
        Replace an existing ``record`` file.
    compensate : str
        Vibration compensation: ``"off"``, ``"model"`` or ``"adaptive"``.
    youngs_error_rel : float
        With ``compensate``: the filter's model has Young's modulus off by this.

    Returns
    -------
    vmeter.instrument.simulation.RunResult
        Output-rate arrays ``t_s``, ``dphi_rad``, ``reading_kg_s``, ``flow_true_kg_s``,
        ``locked``, ``drive_freq_hz``, ``y_act_abs_m``, ``density_kg_m3``, and ``summary``
        (what ``vmeter run --json`` prints: ``summary.as_dict()``).

    Examples
    --------
    >>> import vmeter
    >>> r = vmeter.run(vmeter.load_design(fluid="water", mass_flow_kg_s=1e-4), duration_s=5.0)
    >>> len(r.t_s), float(r.t_s[1] - r.t_s[0])                 # the output rate: 100 Hz
    (500, 0.01)
    >>> s = r.summary                       # on a still casing, after the drive has settled
    >>> f"{s.reading_mean_kg_s:.4g} kg/s read for {s.flow_true_kg_s:g} after {s.settle_s:g} s"
    '9.989e-05 kg/s read for 0.0001 after 3.4 s'
    """
    from pathlib import Path

    from vmeter.app import RunRequest, execute_run
    from vmeter.errors import InputDataError, check_duration_s

    design = _design(design)
    duration_s = check_duration_s(duration_s)
    if duration_s * design.electronics.output_rate_hz < 1:
        raise InputDataError(f"`duration_s` {duration_s:g}: shorter than one output sample "
                             f"({1 / design.electronics.output_rate_hz:g} s): no reading")
    error_rel = _check_compensation(compensate, youngs_error_rel, ("off", "model", "adaptive"))
    if psd is not None and not isinstance(psd, tuple):
        from vmeter.psdfile import read_psd_csv

        psd = read_psd_csv(psd)
    req = RunRequest(design=design, duration_s=duration_s, flow_kg_s=design.flow.mass_flow_kg_s,
                     psd=psd, axis=_check_axis(axis), seed=int(seed),
                     record=False if record is None else Path(record), force=force,
                     progress=False, compensate=compensate, compensate_youngs_error=error_rel)
    result, _meter, _written = execute_run(req)
    return result


def open_recording(path: PathLike) -> Recording:
    """Open a recording (MCAP, simulated or imported) for streaming reads; read-only.

    Returns
    -------
    vmeter.io.reader.Recording
        ``topics``, ``config``, ``duration_s()``, ``blocks(...)``; see :mod:`vmeter.io.reader`.

    Examples
    --------
    >>> import vmeter
    >>> rec = vmeter.open_recording("recordings/table1-exp1.mcap")
    >>> rec.complete, rec.duration_s() > 0
    (True, True)
    """
    from vmeter.io.reader import open_recording as open_

    return open_(path)


def import_file(src: PathLike, out: PathLike, *, mapping: dict[str, str] | None = None,
                units: dict[str, str] | None = None, scales: dict[str, float] | None = None,
                fs_hz: float | None = None, fmt: str | None = None,
                time_column: str | None = None, design_path: PathLike | None = None,
                force: bool = False, unit_override: bool = False) -> ImportResult:
    r"""Turn a foreign file (CSV/TSV, WAV, TDMS, UFF 58, HDF5, another tool's MCAP) into a
    recording ``out`` (``.mcap``), as ``vmeter import`` does; the parameters are those of
    :func:`vmeter.io.importer.import_file`.

    Parameters
    ----------
    src, out : str or Path
        The foreign file, and the recording to write.
    mapping : dict, optional
        Which channel is which signal, e.g. ``{"ay": "acc_y"}`` (default: channels named like
        one: ``ax`` … ``rz``, ``s1``, ``s2``, ``drive``, ``flow_true``, ``reading``).
    units, scales : dict, optional
        A unit per signal (``{"ay": "g"}``), a factor per signal (applied after the unit).
        A unit that contradicts one the file stores is refused unless ``unit_override``.
    fs_hz : float, optional
        Sample rate where the file states none; the rate non-uniform channels resample to.
    fmt, time_column : str, optional
        The format (default: from the extension); a CSV's time column (default: by name).
    design_path : str or Path, optional
        Design TOML recorded with the data (default: the default design).
    force : bool
        Replace an existing ``out``.
    unit_override : bool
        Use ``units`` where they contradict the file's (recorded in the metadata and warned
        about on every figure).

    Returns
    -------
    vmeter.io.importer.ImportResult
        ``out``, ``fs_hz``, ``samples``, ``duration_s``, ``streams``, ``notes``.

    Examples
    --------
    >>> import pathlib, tempfile, vmeter
    >>> scratch = tempfile.TemporaryDirectory()
    >>> tmp = pathlib.Path(scratch.name)
    >>> _ = (tmp / "log.csv").write_text("time_s,ay\n" + "".join(
    ...     f"{i / 100},{(-1) ** i * 0.01}\n" for i in range(500)))
    >>> res = vmeter.import_file(tmp / "log.csv", tmp / "log.mcap")
    >>> res.fs_hz, res.samples, res.streams
    (100.0, 500, ['accel'])
    >>> scratch.cleanup()
    """
    from vmeter.io.importer import import_file as convert

    return convert(src, out, mapping=mapping, units=units, scales=scales, fs_hz=fs_hz, fmt=fmt,
                   time_column=time_column, design_path=design_path, force=force,
                   unit_override=unit_override, command="vmeter.import_file")


def analyze(recording: PathLike | Recording, *, window_s: float = 1.0,
            design: Design | PathLike | None = None,
            sensitivity_rad_s_kg: float | None = None) -> dict:
    """Everything ``vmeter analyze`` reports about one recording
    (:func:`vmeter.offline.analyze`).

    Parameters
    ----------
    recording : str or Path or Recording
    window_s : float
        Window of the RMS-ratio sweep estimate and of the chirp detection, s.
    design : Design or str or Path, optional
        The meter's design (default: the one recorded with the data).
    sensitivity_rad_s_kg : float, optional
        S for the reading Φ = Δφ/S (default: Eq 12 from the design's model).

    Returns
    -------
    dict
        ``accel`` (RMS per axis, VC class), ``error`` (RMS reading error), ``estimate``
        (Eq 16 from the recorded PSD, and measured / estimate), ``sweep``, ``notes``, ... and
        ``_arrays`` (the spectra, for figures).  ``vmeter.offline.to_json`` of it is what
        ``vmeter analyze --json`` prints.

    Examples
    --------
    >>> import vmeter
    >>> r = vmeter.analyze("recordings/table1-exp1.mcap")
    >>> r["complete"], r["accel"]["dominant_axis"]
    (True, 'ay')
    >>> sigma_dphi_rad = r["estimate"]["sigma_dphi_rad"]      # Eq 16 of the recorded PSD
    """
    from vmeter.offline import analyze as analyze_

    if design is not None:
        design = _design(design)
    return analyze_(recording, window_s=window_s, design=design,
                    sensitivity_rad_s_kg=sensitivity_rad_s_kg)


def site(floor: PathLike, designs: Sequence[Design | PathLike] | None = None, *,
         axis: str = "ay", compensate: str = "off", youngs_error_rel: float = 0.0,
         mount=None) -> dict:
    """A floor's vibration class and, per design, the flow error it would cause
    (:func:`vmeter.studies.site.assess_site`, as ``vmeter site`` prints it).

    Parameters
    ----------
    floor : str or Path
        A floor recording (``.mcap``), a PSD CSV (``frequency_hz,psd``) or a curve name
        (``"VC-A"`` … ``"VC-E"``).
    designs : sequence of Design or str or Path, optional
        The designs to assess (default: the default design); a file is labelled by its path,
        a Design by its name.
    axis : str
        Casing axis of the floor's acceleration.
    compensate : str
        ``"model"``: what the model compensation filter leaves with each design's casing
        accelerometer, its model off by ``youngs_error_rel`` in Young's modulus.
    mount : Mount, optional
        An isolator (:class:`vmeter.model.design.Mount`) to weigh as ``vmeter site --mount``
        does: each design also on it (``isolated``, ``isolator``).

    Returns
    -------
    dict
        ``spectrum``, ``rms_m_s2``, ``vc_class``, ``vc_margin`` and ``designs``: per design
        ``flow_error_g_h``, ``sigma_dphi_rad``, ``sensitivity_rad_s_kg``, the band shares.

    Examples
    --------
    >>> import vmeter
    >>> rep = vmeter.site("VC-C")
    >>> rep["vc_class"], [d["design"] for d in rep["designs"]]
    ('VC-C', ['default'])
    """
    from vmeter.errors import DesignError
    from vmeter.model.design import Design
    from vmeter.studies.floor_spectra import load_spectrum
    from vmeter.studies.site import assess_site

    _check_axis(axis)
    error_rel = _check_compensation(compensate, youngs_error_rel, ("off", "model"))
    if designs is None:
        labelled = [("default", load_design(None))]
    else:
        labelled = [(d.name, d) if isinstance(d, Design) else (str(d), load_design(d))
                    for d in designs]
    for _, d in labelled:
        if compensate == "model" and d.accelerometer is None:
            raise DesignError(f"`compensate` 'model': design {d.name!r} has no [accelerometer]")
    models = ()
    if mount is not None:
        from vmeter.model import build_model
        from vmeter.studies.site import isolated

        models = [build_model(x) for _, d in labelled for x in (d, isolated(d, mount))]
    return assess_site(load_spectrum(str(floor), axis, models), labelled, axis, compensate,
                       error_rel, mount)
