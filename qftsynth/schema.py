"""The problem-file schema, ``qftsynth-problem/1``, as data.

The generic pass of :mod:`qftsynth.parsing` (:func:`~qftsynth.parsing.check_schema`) checks
every file against :data:`PROBLEM_SCHEMA` (keys, types, required-ness) before any semantic check,
and the problem-file reference in the docs is generated from the same object, so the two cannot
drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .expr import BLOCKS

__all__ = ["Field", "Table", "PROBLEM_SCHEMA", "iter_fields"]


@dataclass(frozen=True)
class Field:
    """A key of a table: its accepted TOML types, whether required, default and meaning."""

    types: tuple[str, ...]
    doc: str
    required: bool = False
    default: object = None
    example: str = ""


@dataclass(frozen=True)
class Table:
    """A TOML table (or array of tables when ``array`` is true) and its keys."""

    doc: str
    fields: dict[str, Field | Table] = field(default_factory=dict)
    required: bool = False
    array: bool = False
    open_keys: bool = False  # keys are user names (parameter tables)
    value_types: tuple[str, ...] = ()

    @property
    def types(self) -> tuple[str, ...]:
        return ("array of tables",) if self.array else ("table",)


_RANGE = ("number", "[lo, hi]")

_BLOCK_CALLS = ", ".join(f"{name}({', '.join(args)})" for name, (args, _) in BLOCKS.items())

_STRUCTURE: dict[str, Field | Table] = {
    "structure": Field(
        ("string",),
        "Rational expression in s with free parameters; may use the "
        f"named blocks {_BLOCK_CALLS} (their arguments are parameters or "
        "numbers, e.g. k*lead(z, p)).",
        required=True,
        example='"k*(s/z+1)/(s/p+1)"',
    ),
    "params": Table(
        "Each free parameter: a range [lo, hi] searched by synthesis, or a number (fixed).",
        open_keys=True,
        value_types=_RANGE,
        required=True,
    ),
    "initial": Table(
        "Optional starting values for synthesis.", open_keys=True, value_types=("number",)
    ),
    "max_order": Field(
        ("integer",),
        'With structure = "auto" (controller order search, '
        "params gain = [lo, hi] and frequency = [lo, hi]): the highest order "
        "tried, 0–3.",
        default=3,
    ),
}

_TABLE_DOC = (
    ' Or a tabulated weight { table = "file.csv", unit = "abs" | "db" }: a CSV '
    "file (path relative to the problem file) with a header row, then omega (rad/s), "
    "magnitude rows, interpolated log-log; the spec's band must lie inside the "
    "table's range (without a band, the checked and design range must, and the band "
    'becomes the table\'s range); nothing is extrapolated. With column = "NAME" '
    '(and optionally omega = "NAME", default the first column) the magnitudes '
    "are the named column of a wider CSV, e.g. the [plant] frd file."
)
_WEIGHT = ("number", "string", "table")

_SPEC_FIELDS: dict[str, Field | Table] = {
    "kind": Field(
        ("string",),
        "stability | output_disturbance | input_disturbance | "
        "control_effort | tracking | reference_effort | general | disturbance_rms | "
        "robust_performance | "
        "step | steady_state_error | gain_margin | phase_margin | crossover | "
        "disturbance_step. "
        "reference_effort is |F·C·S| (control from the reference through the "
        "prefilter; with [eso] |F·H1'·F_o·C_o·S|); control_effort with [eso] is "
        "|C_total·S|, C_total = H1'(F_o·C_o + H2); general is "
        "|(a + b·C)/(c + d·C)| with the coefficients a, b, c, d below; "
        "disturbance_rms bounds the RMS of the output under white noise through "
        "|D| relative to a reference controller: per plant, "
        "(∫|D·S|²dω / ∫|D·S_ref|²dω)^½ ≤ bound, S_ref = 1/(1 + P·C_ref). "
        "robust_performance (keys w1, w2, evaluate, band, name; no bound) is "
        "|W1·S| + |W2·T| ≤ 1 for every plant (excess 20·log10 of the sum); on a "
        "disk set ([plant.uncertainty]) the exact worst case over every disk, or "
        'with evaluate = "nominal" the maps of the disks\' centres; not with '
        "[eso]; it has no Nichols-chart bound. With a "
        "[sensor], L = P·C·H in every map. step (keys overshoot, settling_time, "
        "band, form, name) is translated into tracking bounds: the upper model "
        "(ωn²/a)(s+a)/(s²+2ζωn s+ωn²), a = ζωn, with exactly that overshoot and 2 % "
        "settling time, the lower model σω_L²/((s+σ)(s²+1.9ω_L s+ω_L²)), σ = 57ω_L, "
        "settling in that time (overshoot < 0.01 %); the report prints the "
        "translation. steady_state_error (keys input, bound, band, name) bounds "
        "|e_ss| of the loop (e = S·r) for a step, ramp or parabola: the checker "
        "evaluates the limit exactly on every member (loop type), synthesis uses "
        "|S(jω)| ≤ bound·ω^k below the lowest design frequency (or on band). "
        "gain_margin (keys value, unit, name), phase_margin (value, name) and "
        "crossover (min, max, name) are properties of every member's loop "
        "L = P·C·H, checked exactly from its crossings on the dense grid: every "
        "phase crossover (∠L = −180° mod 360°) at least the factor value from "
        "|L| = 1 (either way, as python-control's stability_margins), every gain "
        "crossover (|L| = 1) at least value degrees from −180°, |L| ≥ 1 below min "
        "and |L| ≤ 1 above max; synthesis excludes disks around the margin's "
        "segment and arc of the Nichols chart and bounds |L| below min / above max "
        "(docs/howto/spec-forms.md). Not with [eso], dt or disk uncertainty; no "
        "band. disturbance_step (keys disturbance, signal, limit, horizon, safety, "
        "name) limits a time response: y = P·u + G_d·d, u = −C·H·y, and a unit step "
        'in d must keep |u(t)| (signal = "input", u/d = −C·H·G_d/(1 + P·C·H)) or '
        '|y(t)| ("output", y/d = G_d/(1 + P·C·H)) at most limit, for every t '
        "(or t ≤ horizon). The checker simulates every member's closed loop "
        "(python-control, 10 time constants of the slowest closed-loop pole) and "
        "reports 20·log10(peak/limit) with the time of the peak; an unstable loop "
        "fails; members without a rational model, delays, dt, [eso] and disk "
        "uncertainty are refused or not verified. Synthesis is guided by "
        "|C·H·G_d·S| ≤ limit/κ (|G_d·S| for the output), κ = safety at first, "
        "raised after a simulated peak above the limit, lowered when the "
        "surrogate makes the structure infeasible (a bisection).",
        required=True,
        example='"stability"',
    ),
    "value": Field(
        ("number",),
        "gain_margin: the required gain margin, a factor > 1 "
        '(at most 1000), or in dB with unit = "db"; phase_margin: the required '
        "phase margin in degrees, in (0, 180). The excess is reported as "
        "20·log10(required/achieved) in the dB column, and in dB (gain) or degrees "
        "(phase) beside it.",
        example="2 or 60",
    ),
    "unit": Field(
        ("string",), 'gain_margin only: "abs" (value is a factor) or "db".', default="abs"
    ),
    "min": Field(
        ("number", "array"),
        "crossover only: the lowest gain crossover must be at "
        "least min rad/s (|L| ≥ 1 for every ω ≤ min); with a model-list plant also "
        "an array, one per model in the order of [plant] models. The excess is "
        "20·log10(min/ω_c) dB (and min − ω_c rad/s).",
        example="0.08 or [0.19, 0.007, 0.071]",
    ),
    "max": Field(
        ("number", "array"),
        "crossover only: the highest gain crossover must be at "
        "most max rad/s (|L| ≤ 1 for every ω ≥ max); one per model as for min. The "
        "excess is 20·log10(ω_c/max) dB (and ω_c − max rad/s).",
        example="10",
    ),
    "overshoot": Field(
        ("number",),
        "step only, required: largest overshoot of y/r as a fraction in (0, 1).",
        example="0.2",
    ),
    "settling_time": Field(
        ("number",),
        "step only, required: 2 % settling time in seconds "
        "of the slowest acceptable response (and of the upper model).",
        example="15",
    ),
    "input": Field(
        ("string",),
        "steady_state_error only: step | ramp | parabola (a ramp of unit slope, a parabola t²/2).",
        default="step",
    ),
    "bound": Field(
        _WEIGHT + ("array",),
        "Upper bound: a positive number or an expression in "
        "s (all kinds but tracking; disturbance_rms: a number, the RMS ratio)."
        + _TABLE_DOC
        + " With a model-list plant, "
        "also an array of such bounds, one per model in the order of [plant] "
        "models: each member is checked and synthesised against its own bound "
        "(a disk around a model uses that model's bound). With a parametric plant, "
        "also an expression of s and the family's parameters, evaluated at each "
        "member's parameter values.",
        example='1.2 or { table = "ws.csv" } or [1.2, 1.4, 1.3] or "0.0025*k"',
    ),
    "lower": Field(
        _WEIGHT,
        "Lower bound on |F·T| (tracking)." + _TABLE_DOC,
        example='"120/(s^3+17*s^2+82*s+120)"',
    ),
    "upper": Field(
        _WEIGHT,
        "Upper bound on |F·T| (tracking)." + _TABLE_DOC,
        example='"0.6584*(s+30)/(s^2+4*s+19.752)"',
    ),
    "form": Field(
        ("string",),
        "tracking: 'bounds' checks lower ≤ |F·T| ≤ upper on every plant; "
        "'spread' checks max|T|/min|T| ≤ |upper|/|lower|.",
        default="bounds",
    ),
    "band": Field(
        ("[lo, hi]", "table"),
        "Frequency band in rad/s where the spec applies "
        '(default: all frequencies). hi may be inf (TOML float) or "inf": an open '
        "band ω ≥ lo, verified up to the end of the checker's grid (at least a "
        "decade above lo), which the certificate states. Or a table { min = lo } "
        "(ω ≥ lo, open), { max = hi } (ω ≤ hi) or { min = lo, max = hi }.",
        example="[0, 10] or [100, inf] or { min = 100 }",
    ),
    "name": Field(("string",), "Label used in tables and plots."),
    **{
        k: Field(
            ("string", "number"),
            f"general only, required: the coefficient {k} of the "
            "closed-loop map (a + b·C)/(c + d·C) of the controller C, an expression in s, "
            "P (the plant member's response; affine in P, as every closed-loop map is a "
            "Möbius map of P) and H (the sensor, 1 without one). E.g. |T| is a = 0, b = "
            "P*H, c = 1, d = P*H.",
            example={"a": '"0"', "b": '"P*H"', "c": '"1"', "d": '"P*H"'}[k],
        )
        for k in ("a", "b", "c", "d")
    },
    "disturbance": Field(
        _WEIGHT + ("array",),
        "disturbance_rms only, required: |D(jω)|, the "
        "open-loop path from a unit white-noise source to the output (e.g. "
        "the wind torque path G_d·H of (3.22)); with a model-list plant also "
        "an array, one per model." + _TABLE_DOC + " disturbance_step, "
        "required: G_d(s), the path from the disturbance d to the output y, "
        "an expression in s without parameters or delay.",
        example='"0.1/(s*(s + 2))"',
    ),
    "signal": Field(
        ("string",),
        "disturbance_step only, required: input (limit |u(t)|) or output (limit |y(t)|).",
        example='"input"',
    ),
    "limit": Field(
        ("number",),
        "disturbance_step only, required: the largest admissible "
        "|u(t)| (or |y(t)|) after a unit step in d, > 0.",
        example="1",
    ),
    "horizon": Field(
        ("number",),
        "disturbance_step only: the limit applies for 0 ≤ t ≤ "
        "horizon seconds (default: every t ≥ 0, simulated to 10 time constants "
        "of the slowest closed-loop pole, the final value included).",
        example="20",
    ),
    "safety": Field(
        ("number",),
        "disturbance_step only: the initial factor κ > 0 of the "
        "synthesis surrogate |C·H·G_d·S| ≤ limit/κ; synthesis raises it after a "
        "simulated peak above the limit and lowers it when the surrogate makes "
        "the structure infeasible (the checker ignores it).",
        default=1,
    ),
    "w1": Field(
        _WEIGHT + ("array",),
        "robust_performance only, required: W1 of |W1·S| + "
        "|W2·T| ≤ 1, a positive number, an expression in s, a table, an array (one "
        "per model of a model list) or an expression of the family's parameters, as "
        "bound." + _TABLE_DOC,
        example='"2/(20*s + 1)^2"',
    ),
    "w2": Field(
        _WEIGHT + ("array",),
        "robust_performance only, required: W2 of |W1·S| + |W2·T| ≤ 1, in the forms of w1.",
        example='"0.8*(s + 2)/(s + 10)"',
    ),
    "evaluate": Field(
        ("string",),
        "robust_performance only: worst_case (the worst plant of "
        "each disk of a disk set, exact) or nominal (the disks' centres: the "
        "classical test |W1·S0| + |W2·T0| ≤ 1, which with W2 the multiplicative "
        "uncertainty weight is robust performance |W1·S~| ≤ 1 over the disk). "
        "The same on a set without disks.",
        default="worst_case",
    ),
    "reference": Field(
        ("string",),
        "disturbance_rms only, required: the reference controller "
        "C_ref(s) the RMS is compared with (an expression in s).",
        example='"16.33 + 4.387/s"',
    ),
}

_ESO_SPEC_FIELDS: dict[str, Field | Table] = {
    k: v
    for k, v in _SPEC_FIELDS.items()
    if k
    not in (
        "a",
        "b",
        "c",
        "d",
        "overshoot",
        "settling_time",
        "input",
        "disturbance",
        "reference",
        "value",
        "unit",
        "min",
        "max",
        "signal",
        "limit",
        "horizon",
        "safety",
        "w1",
        "w2",
        "evaluate",
    )
}
_ESO_SPEC_FIELDS["kind"] = Field(
    ("string",), "eso_sensitivity | model_matching", required=True, example='"eso_sensitivity"'
)
_ESO_SPEC_FIELDS["bound"] = Field(
    _WEIGHT, "eso_sensitivity: upper bound W_t on |1/(1+P·H1'·H2)| (3.13)." + _TABLE_DOC
)
_ESO_SPEC_FIELDS["lower"] = Field(
    _WEIGHT, "model_matching: lower bound on |P·H1'·F_o/(1+P·H1'·H2)| (3.15)." + _TABLE_DOC
)
_ESO_SPEC_FIELDS["upper"] = Field(_WEIGHT, "model_matching: upper bound (3.15)." + _TABLE_DOC)
_ESO_SPEC_FIELDS["form"] = Field(
    ("string",),
    "model_matching: 'bounds' (3.15) or 'spread', the ratio form of (3.16).",
    default="bounds",
)

PROBLEM_SCHEMA = Table(
    "A qftsynth problem: an uncertain plant set, specifications, and the controller structure "
    "to search.",
    {
        "format": Field(
            ("string",),
            'Must be "qftsynth-problem/1".',
            required=True,
            example='"qftsynth-problem/1"',
        ),
        "name": Field(
            ("string",), "Identifier, [a-z0-9_-]+.", required=True, example='"toolbox-ex2"'
        ),
        "description": Field(("string",), "Free text."),
        "plant": Table(
            "The uncertain plant set: exactly one of expr, models, frd.",
            {
                "expr": Field(
                    ("string",),
                    "Rational expression in s with interval parameters "
                    "(optionally a delay factor exp(-T*s)); with dt, in z instead.",
                    example='"k*a/(s*(s+a))"',
                ),
                "dt": Field(
                    ("number",),
                    "A plant given directly in discrete time: expr (or every "
                    "model of models) is a pulse transfer function in z with this sample "
                    "time Ts (s), coefficients in powers of z, used as given (no "
                    "zero-order hold is applied). The variable is z; s, exp(...) and the "
                    "named blocks are refused (a delay of k samples is z^-k), and the "
                    "plant must be causal (proper in z). The problem is then sampled-data "
                    "at this Ts: [controller] dt may be omitted (it is implied) or must "
                    "equal it, compute_delay applies as with [controller] dt, specs hold on "
                    "the loop P(z)·C(z) up to π/Ts, stability is by the discrete "
                    "closed-loop poles (|z| < 1) of every member. Not with disk "
                    "uncertainty, frd, [sensor] or [eso].",
                    example="0.001",
                ),
                "params": Table(
                    "Each parameter of expr: an interval [lo, hi] or a number. The "
                    "family must be defined over its whole box: an interval with a "
                    "value where expr divides by zero (s/c with c = [0, 60]) is "
                    "refused, naming the parameter.",
                    open_keys=True,
                    value_types=_RANGE,
                ),
                "nominal": Field(
                    ("table", "integer"),
                    "expr: nominal parameter values (default: "
                    "the box's lower corner); models/frd: index of the nominal member "
                    "(default 0; 0-based, in file order for frd).",
                    example="{ k = 1, a = 1 }",
                ),
                "samples": Field(
                    ("integer",),
                    "Grid points per interval parameter (2 to "
                    "1000) of the design sample; the grid contains every vertex. "
                    "Default: chosen from the number n of interval parameters, the "
                    "largest count up to 10 whose grid has at most 300 members and "
                    "never fewer than 2 (the vertices): 10 for n ≤ 2, 6 for n = 3, "
                    "4 for n = 4, 3 for n = 5, 2 from n = 6 on. The checker's own "
                    "sample does not shrink with it: without samples it is the one "
                    "of samples = 10 (see the checker page), and synthesis adds the "
                    "checker's violating members to the design set.",
                ),
                "random": Field(("integer",), "Extra seeded uniformly random members.", default=0),
                "seed": Field(("integer",), "Seed of the random members.", default=0),
                "uncertainty": Table(
                    "Disk uncertainty (eq. 3.8): around a fixed expr (no params), "
                    "or around every member of a parametric family (expr with "
                    "params) or of a model list (models). The checker and "
                    "synthesis take the exact worst case over every disk; "
                    "stability of each disk is the robust-stability condition "
                    "|W·T_i| < 1 (multiplicative) or |W·C·S_i| < 1 (additive) "
                    "around each member.",
                    {
                        "kind": Field(
                            ("string",),
                            "multiplicative (P0·(1+W·Δ)) or additive (P0+W·Δ), |Δ| ≤ 1.",
                            required=True,
                            example='"multiplicative"',
                        ),
                        "weight": Field(
                            ("string", "number"),
                            "W(s).",
                            required=True,
                            example='"(1.59*s+1)/(0.32*s+1)"',
                        ),
                        "points": Field(
                            ("integer",),
                            "Boundary points of the disk per frequency "
                            "(fixed expr only: its template for synthesis and charts).",
                            default=24,
                        ),
                    },
                ),
                "models": Field(
                    ("array of strings",),
                    "A finite set of model expressions without "
                    "free parameters (e.g. one per telescope elevation); with dt, "
                    "expressions in z sharing that sample time.",
                    example='["1/(s*(s+1))", "2/(s*(s+2))"]',
                ),
                "names": Field(("array of strings",), "Names of the models, for tables."),
                "frd": Field(
                    ("string", "table"),
                    "CSV file of measured responses, relative to "
                    "the problem file: header, then omega (rad/s), real, imag per plant. "
                    'Or a table { file = "data.csv", omega = "w_rad_s", ignore = '
                    '["f_Hz", "W2"] } for a file with named columns: the column '
                    "headed omega holds the frequencies in rad/s (default: the first), "
                    "the ignored columns are not plant data (e.g. a bound read by a "
                    "spec's { table, column }), every other column is a member's NAME_re "
                    "followed by its NAME_im (members in file order, nominal counts from "
                    "0). Frequencies must strictly increase, every value be finite.",
                    example='"data/measured.csv"',
                ),
            },
            required=True,
        ),
        "frequencies": Table(
            "Frequency grids.",
            {
                "design": Field(
                    ("array of numbers",),
                    "Design frequencies (rad/s) where synthesis "
                    "starts and Nichols bounds are drawn.",
                    required=True,
                    example="[0.1, 0.5, 1, 2, 15, 100]",
                ),
                "check": Table(
                    "Dense grid of the checker (default: a decade below the lowest to a "
                    "decade above the highest design frequency, 2000 points).",
                    {
                        "min": Field(("number",), "Lowest frequency, rad/s."),
                        "max": Field(
                            ("number",),
                            "Highest frequency, rad/s. Specs without a band "
                            "(or with an open one) hold for every ω and are also checked "
                            "past min and max, out to 30× beyond the slowest and fastest pole "
                            "or zero of the loop.",
                        ),
                        "points": Field(("integer",), "Log-spaced points (≥ 10).", default=2000),
                    },
                ),
                "phase_step": Field(
                    ("number",),
                    "Phase grid step of the Nichols bounds, degrees (from 0 to −360).",
                    default=1.0,
                ),
            },
            required=True,
        ),
        "spec": Table(
            "A specification; repeat the table for several.",
            _SPEC_FIELDS,
            required=True,
            array=True,
        ),
        "sensor": Table(
            "Sensor (feedback-path) dynamics H: the loop is L = P·C·H in every "
            "map (S = 1/(1+L), T = L/(1+L), y/r = F·P·C·S, u/r = F·C·S), closed-"
            "loop stability is that of P·C·H. Not with [eso].",
            {
                "expr": Field(
                    ("string",),
                    "H(s): a proper expression in s without parameters "
                    "(a delay factor exp(-T*s) is allowed).",
                    required=True,
                    example='"1/(s/200 + 1)"',
                ),
            },
        ),
        "controller": Table(
            "The controller structure to search (synthesis).",
            {
                **_STRUCTURE,
                "dt": Field(
                    ("number",),
                    "Sample time Ts (s): a sampled-data problem. The plant "
                    "is driven through a zero-order hold and sampled; synthesis designs "
                    "the structure in the w-plane w = (2/Ts)(z−1)/(z+1) and returns the "
                    "discrete controller (and prefilter) in z; specs hold on the sampled "
                    "loop P_d(z)·C(z) up to the Nyquist frequency π/Ts (design frequencies "
                    'and finite band ends must lie below it, "inf" ends there); the '
                    "certificate has the discrete closed-loop poles of every sampled "
                    "member. Plant delays must be whole samples. With [eso], C_o, F_o and F "
                    "are discrete and the ESO is mapped by Tustin at Ts. Not with "
                    "[sensor] or general specs.",
                    example="0.02",
                ),
                "compute_delay": Field(
                    ("integer",),
                    "With dt: computational delay in samples (0–100), an extra z^-k in the loop.",
                    default=0,
                ),
            },
        ),
        "prefilter": Table("The prefilter structure to search (synthesis).", _STRUCTURE),
        "objective": Table(
            "What synthesis optimises.",
            {
                "kind": Field(
                    ("string",),
                    "min_hf_gain (high-frequency gain of C in dB), "
                    "max_lf_gain, min_crossover, or min_peak_effort ([eso] problems: "
                    "the peak noise-to-command gain max |C_total·S| over plants and "
                    "frequencies).",
                    default="min_hf_gain",
                ),
            },
        ),
        "solver": Table(
            "Synthesis options.",
            {
                "backend": Field(
                    ("string",),
                    "auto | convex | nlp | cvxpy (the convex backend's "
                    "cone steps posed with cvxpy, solved by `conic`).",
                    default="auto",
                ),
                "conic": Field(
                    ("string",),
                    "Conic solver of the cvxpy backend: any installed "
                    "cvxpy solver that handles second-order cones (CLARABEL, SCS, ECOS, "
                    "MOSEK, ...).",
                    default="CLARABEL",
                ),
                "seed": Field(("integer",), "Seed of multi-starts and random choices.", default=0),
                "time_limit": Field(("number",), "Wall-clock limit in seconds.", default=120),
                "starts": Field(
                    ("integer",),
                    "Certified starts wanted before the search stops "
                    "(1–64): more starts, more evidence that the best design is the "
                    "best of its structure; failed starts are retried until the time "
                    "limit.",
                    default=2,
                ),
            },
        ),
        "check": Table(
            "Options of the independent checker.",
            {
                "plants": Field(
                    ("integer",),
                    "Random plant members checked beyond the vertices and grid (parametric sets).",
                    default=2000,
                ),
                "seed": Field(
                    ("integer",),
                    "Seed of the checker's plant sample (kept apart from the solver's).",
                    default=1,
                ),
                "refine": Field(
                    ("boolean",),
                    "Add grid points around lightly damped poles and zeros of the loop.",
                    default=True,
                ),
            },
        ),
        "eso": Table(
            "Extended state observer (chapter 3). When present, [[spec]], [controller] "
            "and [prefilter] apply to the outer loop on F_o·P_e.",
            {
                "order": Field(
                    ("integer",), "Model order n (y⁽ⁿ⁾ = f + b0·u).", required=True, example="2"
                ),
                "b0": Field(
                    ("number", "[lo, hi]"),
                    "Input gain of the ESO model; a range frees "
                    "it in synthesis (scanned with ω0 in stage (i), then a variable of the "
                    "joint final stage).",
                    required=True,
                    example="0.02",
                ),
                "omega0": Field(
                    ("number", "[lo, hi]"),
                    "Observer bandwidth ω0 (rad/s); a range "
                    "lets synthesis choose the smallest that meets eso_sensitivity.",
                    required=True,
                    example="[0.5, 20]",
                ),
                "feedforward": Table(
                    "Feed-forward filter F_o of the ESO loop (default the notch "
                    "(s²+2aω_n s+ω_n²)/(s²+2bω_n s+ω_n²)).",
                    _STRUCTURE,
                ),
                "spec": Table(
                    "ESO specification (3.13), (3.15), (3.16); repeat for several.",
                    _ESO_SPEC_FIELDS,
                    array=True,
                ),
            },
        ),
    },
    required=True,
)


def iter_fields(table: Table = PROBLEM_SCHEMA, prefix: str = ""):
    """Yield ``(dotted_key, Field | Table)`` for every key of the schema, depth first."""
    for name, item in table.fields.items():
        key = f"{prefix}.{name}" if prefix else name
        yield key, item
        if isinstance(item, Table):
            yield from iter_fields(item, key)
