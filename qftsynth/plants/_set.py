"""The :class:`PlantSet`: one interface over every kind of plant set.  The work that belongs
to one kind lives in that kind's module (``_family``, ``_model``, ``_measured``, ``_disk``;
ZOH and w-plane in :mod:`qftsynth.sampling`); this class dispatches on the kind, keeps the
source of the members and memoises what is derived from it."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import InputError
from ..expr import Expression
from . import _disk, _family, _measured
from ._family import MAX_MEMBERS
from ._model import (
    RationalModel,
    fixed_model,
    lti_to_rational,
    model_list_response,
    model_list_source,
)


class PlantSet:
    """A finite sampled family of SISO plants.

    Do not call the constructor; use :meth:`from_expression`, :meth:`from_models`,
    :meth:`from_frd`, :meth:`from_csv` or :meth:`from_disk`.  Instances are immutable.

    Attributes
    ----------
    kind : {"parametric", "models", "frd", "disk"}
    size : int
        Number of members.
    nominal_index : int
        Index of the nominal member in every response array.
    labels : tuple of str
        A human-readable name per member (parameter values, model name, disk angle).

    Parameters
    ----------
    kind : {"parametric", "models", "frd", "disk"}
        The form of the set; its module (``_family``, ``_measured``, ``_disk``) reads
        ``source``.
    labels : sequence of str
        One name per member.
    nominal_index : int
        The nominal member.
    source : dict
        What the form's module needs to answer responses and samples (the expression and
        its box, the models, the measured data, the disk); built by the ``from_*``
        constructors.
    """

    kind: str

    def __init__(self, *, kind: str, labels: Sequence[str], nominal_index: int, source: dict):
        self.kind = kind
        self.labels = tuple(labels)
        self.nominal_index = int(nominal_index)
        self._source = source
        # a plant set never changes, so derived members are computed once: the checker asks
        # for the same sample and its rational models at every exchange round
        self._memo: dict = {}

    def _with_source(self, **entries) -> PlantSet:
        """The same members with source entries added or replaced."""
        return PlantSet(
            kind=self.kind,
            labels=self.labels,
            nominal_index=self.nominal_index,
            source={**self._source, **entries},
        )

    # -- constructors -----------------------------------------------------------------------

    @classmethod
    def from_expression(
        cls,
        expr: str | Expression,
        params: Mapping[str, float | Sequence[float]],
        nominal: Mapping[str, float] | None = None,
        *,
        samples: int | None = None,
        random: int = 0,
        seed: int = 0,
        dt: float | None = None,
    ) -> PlantSet:
        """Sample an expression whose parameters are numbers or intervals ``[lo, hi]``.

        The sample is the grid of ``samples`` points per interval parameter (which contains
        every vertex of the box), plus ``random`` seeded uniform points, plus the nominal.
        Without ``samples`` the per-axis count depends on the number of interval parameters
        (:func:`default_axis_samples`: at most :data:`DESIGN_BUDGET` grid members, never fewer
        than the vertices); the checker's :meth:`resample` is then the one of
        ``samples = DEFAULT_SAMPLES``, as dense as before.

        Parameters
        ----------
        expr : str or Expression
            Rational function of ``s``, e.g. ``"k*a/(s*(s+a))"``.
        params : mapping
            Each parameter of ``expr`` as a number (fixed) or ``[lo, hi]`` interval.
        nominal : mapping, optional
            Nominal values; default the lower corner of the box.
        samples : int, optional
            Grid points per interval parameter (>= 2); default: chosen from the number of
            interval parameters (see above).
        random : int
            Extra uniformly random members (seeded by ``seed``).
        dt : float, optional
            A plant given directly in discrete time: ``expr`` is a transfer function in ``z``
            with sample time ``dt`` (no ZOH is applied to it; :attr:`sampling` is set).
        """
        labels, source = _family.expression_source(
            expr, params, nominal, samples=samples, random=random, seed=seed, dt=dt
        )
        return cls(kind="parametric", labels=labels, nominal_index=0, source=source)

    @classmethod
    def from_models(
        cls,
        models: Sequence[str | Expression | object],
        *,
        names: Sequence[str] | None = None,
        nominal: int = 0,
        dt: float | None = None,
    ) -> PlantSet:
        """A finite set of models: expressions in ``s`` or python-control SISO LTI objects.

        With ``dt`` the models are given in discrete time, all with that sample time:
        expressions in ``z`` or discrete python-control models (no ZOH is applied to them;
        :attr:`sampling` is set).
        """
        labels, source = model_list_source(models, names, nominal, dt)
        return cls(kind="models", labels=labels, nominal_index=nominal, source=source)

    @classmethod
    def from_family(
        cls,
        family: Callable[..., object],
        params: Mapping[str, float | Sequence[float]],
        nominal: Mapping[str, float] | None = None,
        *,
        samples: int | None = None,
        random: int = 0,
        seed: int = 0,
    ) -> PlantSet:
        """A family given as a function of named parameters, e.g. ``lambda k, a: control.tf(...)``.

        The function is sampled like an expression (:meth:`from_expression`): the nominal,
        the grid of ``samples`` points per interval parameter (every vertex of the box among
        them) and ``random`` seeded points.  Without ``samples`` the per-axis count is
        :func:`default_axis_samples` with ``top = 5`` (every member is a call of user code)
        and the checker's sample is the one of ``samples = 5``.  Each call must return a model
        accepted by :meth:`from_models` (a python-control SISO LTI object or an expression
        string).
        The checker's :meth:`resample` calls the function again on its own, denser sample.

        Parameters
        ----------
        family : callable
            Called with the parameters as keyword arguments.
        params : mapping
            Each parameter as a number (fixed) or an interval ``[lo, hi]``.
        nominal : mapping, optional
            Nominal values; default the lower corner of the box.
        samples : int, optional
            Grid points per interval parameter (>= 2); default: chosen from the number of
            interval parameters.
        """
        labels, source = _family.function_source(
            family, params, nominal, samples=samples, random=random, seed=seed
        )
        return cls(kind="models", labels=labels, nominal_index=0, source=source)

    @classmethod
    def from_frd(
        cls,
        omega: Sequence[float] | np.ndarray,
        responses: np.ndarray,
        *,
        names: Sequence[str] | None = None,
        nominal: int = 0,
    ) -> PlantSet:
        """Measured frequency responses ``responses[i, k]`` of plant ``i`` at ``omega[k]``.

        Between measured frequencies the response is interpolated linearly in log-magnitude and
        unwrapped phase against log frequency; outside the measured range it is not defined and
        evaluation raises.
        """
        labels, source = _measured.frd_source(omega, responses, names, nominal)
        return cls(kind="frd", labels=labels, nominal_index=nominal, source=source)

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        *,
        nominal: int = 0,
        omega: str | None = None,
        ignore: Sequence[str] | None = None,
    ) -> PlantSet:
        """Read measured data from a CSV file (``#`` lines are comments, ``omega`` in rad/s).

        Two layouts.  Without ``omega`` and ``ignore``: a header row, then
        ``omega, re_1, im_1, re_2, im_2, ...`` (the names come from the header, a ``_re`` /
        ``.re`` suffix dropped).  With either (the *named-column* layout): the column headed
        ``omega`` holds the frequencies (default: the first column), the columns named in
        ``ignore`` are not plant data (a tabulated bound in the same file, a frequency in Hz),
        and every other column is one member's real part ``NAME_re`` immediately followed by
        its imaginary part ``NAME_im``; the members are named ``NAME``, in file order.

        Parameters
        ----------
        path : str or Path
        nominal : int
            Index (0-based, in file order) of the nominal member.
        omega : str, optional
            Header of the frequency column (named-column layout).
        ignore : sequence of str, optional
            Headers of the columns that are not plant data (named-column layout).

        Raises
        ------
        InputError
            Naming the file and the offending line or header: a missing file, a ragged row, a
            non-numeric or non-finite value, an unpaired column, frequencies that do not
            strictly increase, a nominal index out of range.
        """
        path = Path(path)
        w, resp, names = _measured.read_frd_csv(path, omega, ignore)
        try:
            return cls.from_frd(w, resp, names=names, nominal=nominal)
        except InputError as err:
            raise err.located(file=str(path)) from None

    @classmethod
    def from_disk(
        cls,
        nominal: str | Expression | object,
        weight: str | Expression | object,
        kind: Literal["multiplicative", "additive"] = "multiplicative",
        *,
        points: int = 24,
    ) -> PlantSet:
        """Nominal ``P0`` with disk uncertainty ``|Δ| <= 1`` weighted by ``W`` (eq. 3.8).

        Members are ``P0*(1 + W*exp(j*θ_k))`` (multiplicative) or ``P0 + W*exp(j*θ_k)``
        (additive) for ``points`` angles ``θ_k`` on the disk boundary, plus the nominal.  They are
        template points, not LTI systems; stability of the whole disk family is the robust
        stability condition ``|W*T0| < 1`` (multiplicative) or ``|W*C*S0| < 1`` (additive),
        which the checker tests.
        """
        labels, source = _disk.disk_source(nominal, weight, kind, points)
        return cls(kind="disk", labels=labels, nominal_index=0, source=source)

    def with_member_disks(
        self,
        weight: str | Expression | object,
        kind: Literal["multiplicative", "additive"] = "multiplicative",
    ) -> PlantSet:
        """The same family with a disk ``|Δ| <= 1`` around every member (eq. 3.8 per member).

        Member ``P_i`` becomes the set ``P_i*(1 + W*Δ)`` (multiplicative) or ``P_i + W*Δ``
        (additive).  Responses stay those of the members (the disks' centres); the checker
        and synthesis take the worst case over each disk exactly, from its centre and radius
        (:meth:`disk_radius`), and stability of every disk is the robust-stability condition
        around each member.  Parametric families and model lists only.
        """
        if self.kind not in ("parametric", "models"):
            raise InputError(
                "disks around members need a parametric family or a model list", key="uncertainty"
            )
        if self.discrete_dt is not None:
            raise InputError(
                "disk uncertainty is not supported with a plant given in z (dt)", key="uncertainty"
            )
        _disk.check_kind(kind)
        w = fixed_model(weight, "uncertainty.weight")
        return self._with_source(member_disk=(w, kind))

    @property
    def member_disk(self) -> tuple[RationalModel, str] | None:
        """``(W, kind)`` of the disks around every member (:meth:`with_member_disks`), else
        None."""
        return self._source.get("member_disk")

    def disk_radius(self, omega: np.ndarray, centers: np.ndarray) -> np.ndarray:
        """Radius of each member's disk at ``omega`` for member responses ``centers``
        (n_rows, n_freq): ``|P_i·W|`` (multiplicative) or ``|W|`` (additive)."""
        assert self.member_disk is not None, "disk_radius needs disks around the members"
        return _disk.disk_radius(self.member_disk, omega, centers)

    # -- queries ----------------------------------------------------------------------------

    @property
    def size(self) -> int:
        return len(self.labels)

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return f"PlantSet(kind={self.kind!r}, size={self.size})"

    @property
    def has_rational_members(self) -> bool:
        """Whether every member has a rational model (closed-loop poles can be computed)."""
        return self.kind in ("parametric", "models")

    @property
    def frequency_range(self) -> tuple[float, float] | None:
        """Measured range for ``frd`` sets (responses exist only there), else None."""
        if self.kind == "frd":
            w = self._source["omega"]
            return float(w[0]), float(w[-1])
        return None

    @property
    def measured_frequencies(self) -> np.ndarray | None:
        """The measured frequencies (rad/s) of an ``frd`` set, else None."""
        return self._source["omega"].copy() if self.kind == "frd" else None

    @property
    def member_index(self) -> np.ndarray:
        """For every response row, the index of the model it belongs to (per-member bounds).

        A model list answers ``0..n-1``; a disk around each model repeats the model's index
        for every point of its disk.  Other kinds have one member per row.
        """
        idx = self._source.get("member_index")
        return np.arange(self.size) if idx is None else np.asarray(idx).copy()

    @property
    def member_keys(self) -> np.ndarray:
        """What a per-member bound reads of every response row.

        A parametric family answers its parameter values: a structured array with one float
        field per parameter (interval and fixed), one record per member, for bounds that are
        functions of the parameters (:class:`~qftsynth.specs.ParameterWeight`).  Every other
        set answers :attr:`member_index`.  Rows are indexed, sliced and concatenated like the
        response rows.
        """
        if self.kind != "parametric" or "names" not in self._source:
            return self.member_index
        if "member_keys" not in self._memo:
            self._memo["member_keys"] = _family.parameter_records(self._source)
        return self._memo["member_keys"].copy()

    @property
    def model_count(self) -> int | None:
        """Number of models of a model list (with or without disks around them), else None."""
        if self.kind == "models":
            return len(self._source["rationals"])
        return None

    def response(
        self, omega: Sequence[float] | np.ndarray, members: slice | np.ndarray | None = None
    ) -> np.ndarray:
        """Templates: the response of every member at ``s = j*omega``.

        Returns
        -------
        ndarray of complex, shape (n_members, n_freq)
        """
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        sel = slice(None) if members is None else members
        src = self._source
        if "sampling" in src:
            from ..sampling import zoh_response

            return zoh_response(self.zoh_models(), np.arange(self.size)[sel], w, src["sampling"].dt)
        if self.kind == "parametric":
            return _family.family_response(src, w, sel)
        if self.kind == "models":
            return model_list_response(src, w, np.arange(self.size)[sel])
        if self.kind == "frd":
            return _measured.frd_response(src, w)[sel]
        return _disk.disk_response(src, w, sel)

    def nominal_response(self, omega) -> np.ndarray:
        """Response of the nominal member, shape ``(n_freq,)``."""
        idx = np.array([self.nominal_index])
        return self.response(omega, idx)[0]

    def member_rationals(self, idx: Sequence[int]) -> list[RationalModel]:
        """Coefficient-only rational models of the members ``idx`` — of a parametric set
        without converting the whole sample (the design set adds a few checker members)."""
        if self.kind == "parametric" and "sampling" not in self._source:
            return _family.coefficient_models(self._source, idx)
        models = self.rational_models()
        return [models[i] for i in idx]

    def rational_models(self) -> list[RationalModel]:
        """A rational model per member (parametric and model-list sets only)."""
        if "rational" not in self._memo:
            self._memo["rational"] = tuple(self._rational_models())
        return list(self._memo["rational"])

    def _rational_models(self) -> list[RationalModel]:
        src = self._source
        if "sampling" in src:
            # the computational delay is a delay of whole samples in front of the plant: the
            # ZOH-sampled member times z^-k, which the checker's discrete closed loop builds
            extra = src["sampling"].compute_delay * src["sampling"].dt
            base = PlantSet(
                kind=self.kind,
                labels=self.labels,
                nominal_index=self.nominal_index,
                source={k: v for k, v in src.items() if k != "sampling"},
            )
            return [
                RationalModel(m.num, m.den, m.delay + extra, m.ss, m.dt)
                for m in base.rational_models()
            ]
        if self.kind == "models":
            return list(src["rationals"])
        if self.kind == "parametric":
            return _family.family_models(src)
        raise InputError(f"a {self.kind} plant set has no rational members")

    def parameter_values(self) -> tuple[tuple[str, ...], np.ndarray] | None:
        """Names and values (one row per member) of interval parameters, parametric sets."""
        if self.kind != "parametric":
            return None
        return tuple(self._source["names"]), self._source["points"].copy()

    def disk(self):
        """(nominal, weight, kind) of a disk set, else None."""
        if self.kind != "disk":
            return None
        src = self._source
        return src["p0"], src["w"], src["mode"]

    def transfer_functions(self) -> list:
        """python-control transfer functions of the rational members (delays dropped)."""
        return [m.transfer_function() for m in self.rational_models()]

    def nominal_model(self) -> RationalModel | None:
        """Rational model of the nominal member, where one exists."""
        if "sampling" in self._source:
            return self.rational_models()[self.nominal_index]
        if self.has_rational_members:
            if self.kind == "parametric":
                return _family.family_nominal_model(self._source)
            return self._source["rationals"][self.nominal_index]
        if self.kind == "disk":
            p0 = self._source["p0"]
            return p0 if isinstance(p0, RationalModel) else None
        return None

    # -- the checker's sample ---------------------------------------------------------------

    def resample(
        self, *, random: int, seed: int, samples: int | None = None, disk_points: int = 72
    ) -> PlantSet:
        """A denser sample of the same family, for the independent checker.

        Parametric sets get every vertex, a grid of ``samples`` points per parameter (default
        5), and ``random`` uniform members drawn with ``seed`` — points the optimiser has
        not seen; so do families given as a function (:meth:`from_family`).  Model lists and
        measured data are returned whole; disks get ``disk_points`` boundary points.
        """
        key = ("resample", int(random), int(seed), samples, int(disk_points))
        if key not in self._memo:
            out = self._resample(random=random, seed=seed, samples=samples, disk_points=disk_points)
            if self.sampling is not None and out.sampling != self.sampling:
                # a plant given in z is born sampled without the computational delay
                out = out.sampled(self.sampling)
            self._memo[key] = out
        return self._memo[key]

    def _resample(
        self, *, random: int, seed: int, samples: int | None, disk_points: int
    ) -> PlantSet:
        src = self._source
        if "resampler" in src:
            # a derived set (the w-plane set of a sampled-data problem) re-draws its source
            return src["resampler"](
                random=random, seed=seed, samples=samples, disk_points=disk_points
            )
        if self.kind == "parametric":
            n_free = _family.free_axes(src["intervals"])
            per = _family.checker_axis_samples(
                n_free, samples, src.get("samples", 5), MAX_MEMBERS // 10
            )
            if 2**n_free > MAX_MEMBERS // 10:
                raise InputError(
                    f"{n_free} interval parameters have too many vertices to check exhaustively"
                )
            out = PlantSet.from_expression(
                src["expr"],
                {**src["fixed"], **src["intervals"]},
                src["nominal"],
                samples=per,
                random=random,
                seed=seed,
                dt=src.get("discrete_dt"),
            )
            out = out._members(_family.first_occurrences(out._source["points"]))
            if self.member_disk is not None:
                out = out._with_source(member_disk=self.member_disk)
            return out
        if self.kind == "disk":
            labels, source = _disk.checker_disk(src, disk_points)
            return PlantSet(kind="disk", labels=labels, nominal_index=0, source=source)
        if "family" in src:
            # a callable family is re-drawn like a parametric set: the checker sees points
            # the optimiser has not seen; every member is a call of user code: keep the grid
            # moderate
            family, fixed, intervals, nom, n = src["family"]
            n_free = _family.free_axes(intervals)
            per = _family.checker_axis_samples(n_free, samples, n, MAX_MEMBERS // 100)
            out = PlantSet.from_family(
                family, {**fixed, **intervals}, nom, samples=per, random=random, seed=seed
            )
            # the family's points, drawn again (from_family keeps only their models)
            pts = _family.box_points(intervals, nom, per, random, seed)[1]
            return out._members(_family.first_occurrences(pts))
        return self

    def _members(self, keep: np.ndarray) -> PlantSet:
        """The members ``keep`` (increasing, the nominal among them) of a parametric set or of
        a family given as a function: the checker's sample without repeated members."""
        if keep.size == self.size:
            return self
        src = dict(self._source)
        if "points" in src:
            src["points"] = src["points"][keep]
        for k in ("rationals", "exprs"):
            if k in src:
                src[k] = [src[k][i] for i in keep]
        nominal = int(np.flatnonzero(keep == self.nominal_index)[0])
        return PlantSet(
            kind=self.kind, labels=[self.labels[i] for i in keep], nominal_index=nominal, source=src
        )

    # -- sampled-data (docs/howto/sampled-data.md) -----------------------------------------

    @property
    def sampling(self):
        """The :class:`~qftsynth.sampling.Sampling` of a ZOH-sampled set (:meth:`sampled`) or of
        a plant given in z (its ``dt``, no computational delay until :meth:`sampled`), or
        None."""
        return self._source.get("sampling")

    @property
    def discrete_dt(self) -> float | None:
        """The sample time of a plant given directly in z (``dt``), else None."""
        return self._source.get("discrete_dt")

    def sampled(self, sampling) -> PlantSet:
        """The same members seen by a digital controller through a ZOH and a sampler.

        Responses become those of the ZOH discretisation at ``z = e^{jωTs}``, times ``z^-k``
        for delays of whole samples (the member's own and the computational delay of
        ``sampling``); rational models keep the continuous member with the computational
        delay added, which the checker discretises for the discrete closed-loop poles.
        Parametric families and model lists without member disks only.  A plant given in z is
        sampled already: this adds the computational delay of ``sampling``, whose ``dt`` must
        be the plant's.
        """
        from ..sampling import delay_samples

        if self.kind not in ("parametric", "models") or self.member_disk is not None:
            raise InputError(
                "sampled-data problems ([controller] dt) need rational plant "
                "members (expr or models, without disk uncertainty)",
                key="frd" if self.kind == "frd" else "uncertainty",
            )
        if "family" in self._source:
            raise InputError("sampled-data problems need an expr or a models plant")
        ddt = self.discrete_dt
        if ddt is not None and abs(sampling.dt - ddt) > 1e-9 * ddt:
            raise InputError(
                f"the plant is given in z with dt = {ddt:g} s; the controller's "
                f"sample time must be the same, got {sampling.dt:g} s",
                key="dt",
            )
        models = self.rational_models() if self.kind == "models" else [self.nominal_model()]
        for i, m in enumerate(models):  # every delay must be whole samples, checked now
            if m is not None and m.delay:
                try:
                    delay_samples(m.delay, sampling.dt)
                except InputError as err:
                    raise err.located(
                        key_prefix="expr" if self.kind == "parametric" else f"models[{i}]"
                    ) from None
        return self._with_source(sampling=sampling)

    def zoh_models(self) -> list[tuple]:
        """The ZOH discretisation of every member of a sampled set, ``(form, data, k)``.

        A plant given in z (:attr:`discrete_dt`) bypasses the ZOH: its members are their own
        ``("tf", (num(z), den(z)), k)``.

        ``form`` is ``"tf"`` with ``data = (num_d, den_d)`` in powers of z (low-order members,
        computed for the whole set in one stacked matrix exponential,
        :func:`~qftsynth.sampling.zoh_batch`) or ``"ss"`` with a discrete
        :class:`control.StateSpace` (members that carry a state space); ``k`` is the delay in
        samples (the member's own plus the computational delay).
        """
        if "zoh" not in self._memo:
            from ..sampling import zoh_forms

            # a plant given in z is already the pulse transfer function: no ZOH; the delay
            # (the computational one) is whole samples
            self._memo["zoh"] = zoh_forms(
                self.rational_models(),
                self._source["sampling"].dt,
                given_in_z=self.discrete_dt is not None,
            )
        return list(self._memo["zoh"])

    def w_plane(self) -> PlantSet:
        """The w-plane equivalents ``P_w(w) = P_d((1 + wTs/2)/(1 − wTs/2))`` of a sampled set.

        Continuous-time members (rational in w) for the synthesis engine, with the same
        members, labels and nominal, as a model list; its :meth:`resample` is the w-plane set
        of this set's resample, so the engine's own checks see the same dense members the
        final check on the sampled loop does.
        """
        from ..sampling import w_plane_equivalents

        smp = self._source.get("sampling")
        if smp is None:
            raise ValueError("w_plane needs a sampled set (PlantSet.sampled)")
        if "w_plane" in self._memo:
            return self._memo["w_plane"]
        rationals = [
            RationalModel(*eq) if isinstance(eq, tuple) else lti_to_rational(eq)[0]
            for eq in w_plane_equivalents(self.zoh_models(), smp.dt)
        ]
        parent = self

        def resampler(**kw) -> PlantSet:
            return parent.resample(**kw).w_plane()

        out = PlantSet(
            kind="models",
            labels=self.labels,
            nominal_index=self.nominal_index,
            source={
                "rationals": rationals,
                "exprs": [None] * len(rationals),
                "resampler": resampler,
            },
        )
        self._memo["w_plane"] = out
        return out
