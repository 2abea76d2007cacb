"""The vehicle parameter set: Table 1 of the paper, one frozen dataclass.

This is the only table of vehicle parameters in the project. FMU start values, SSP
defaults and command-line defaults are all read from it. Field names are the FMU
variable names (SNAME notation: ``X_udot`` is the surge added-mass derivative
X_u̇, ``X_uu`` the quadratic damping X_{|u|u}). Signs follow Fossen: hydrodynamic
derivatives are negative, so the added-mass and damping matrices are positive.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from . import tables
from .tables import parameter_field as _p
from .errors import ParameterError

if TYPE_CHECKING:
    import numpy as np

#: (row, column), 0-based, of the entries of M, M^-1 and D_L that can be nonzero: the blocks
#: (u), (p), (v, r), (w, q). Every other entry is zero for every parameter set.
BLOCK_ENTRIES = ((0, 0), (1, 1), (1, 5), (2, 2), (2, 4), (3, 3), (4, 2), (4, 4), (5, 1), (5, 5))

#: The 2 x 2 blocks, as (row/column of the first DOF, of the second).
PAIRS = ((1, 5), (2, 4))


@dataclass(frozen=True)
class VehicleParameters:
    """Rigid-body and hydrodynamic parameters of the test AUV (Table 1, canonical columns).

    The origin is the centre of gravity (r_g = 0) and the vehicle is neutrally buoyant
    with CB = CG, so g(eta) = 0. The eight coupling derivatives default to zero (the
    paper's model is diagonal); :meth:`with_couplings` adds the axisymmetric test
    pattern of the insensitivity study (docs/model.md).
    """

    m: float = _p(183.0, "kg", "mass")
    I_x: float = _p(3.0, "kg m2", "roll inertia about the CG")
    I_y: float = _p(95.0, "kg m2", "pitch inertia about the CG")
    I_z: float = _p(95.0, "kg m2", "yaw inertia about the CG")
    X_udot: float = _p(-13.0, "kg", "surge added mass derivative X_u'")
    Y_vdot: float = _p(-257.0, "kg", "sway added mass derivative Y_v'")
    Z_wdot: float = _p(-257.0, "kg", "heave added mass derivative Z_w'")
    K_pdot: float = _p(0.0, "kg m2", "roll added inertia derivative K_p'")
    M_qdot: float = _p(-86.0, "kg m2", "pitch added inertia derivative M_q'")
    N_rdot: float = _p(-86.0, "kg m2", "yaw added inertia derivative N_r'")
    X_u: float = _p(-49.0, "kg/s", "linear surge damping")
    Y_v: float = _p(-243.0, "kg/s", "linear sway damping")
    Z_w: float = _p(-230.0, "kg/s", "linear heave damping")
    K_p: float = _p(0.0, "kg m2/s", "linear roll damping")
    M_q: float = _p(-140.0, "kg m2/s", "linear pitch damping")
    N_r: float = _p(-160.0, "kg m2/s", "linear yaw damping")
    X_uu: float = _p(-16.0, "kg/m", "quadratic surge damping X_|u|u")
    Y_vv: float = _p(-542.0, "kg/m", "quadratic sway damping Y_|v|v")
    Z_ww: float = _p(-422.0, "kg/m", "quadratic heave damping Z_|w|w")
    K_pp: float = _p(0.0, "kg m2", "quadratic roll damping K_|p|p")
    M_qq: float = _p(-62.0, "kg m2", "quadratic pitch damping M_|q|q")
    N_rr: float = _p(-78.0, "kg m2", "quadratic yaw damping N_|r|r")
    Y_rdot: float = _p(0.0, "kg m", "sway-yaw added mass coupling Y_r' (M_A[1,5] = -Y_r')")
    N_vdot: float = _p(0.0, "kg m", "yaw-sway added mass coupling N_v' (M_A[5,1] = -N_v')")
    Z_qdot: float = _p(0.0, "kg m", "heave-pitch added mass coupling Z_q' (M_A[2,4] = -Z_q')")
    M_wdot: float = _p(0.0, "kg m", "pitch-heave added mass coupling M_w' (M_A[4,2] = -M_w')")
    Y_r: float = _p(0.0, "kg m/s", "sway-yaw linear damping coupling (D[1,5] = -Y_r)")
    N_v: float = _p(0.0, "kg m/s", "yaw-sway linear damping coupling (D[5,1] = -N_v)")
    Z_q: float = _p(0.0, "kg m/s", "heave-pitch linear damping coupling (D[2,4] = -Z_q)")
    M_w: float = _p(0.0, "kg m/s", "pitch-heave linear damping coupling (D[4,2] = -M_w)")

    def __post_init__(self) -> None:
        problems = []
        for f in dataclasses.fields(self):
            try:
                object.__setattr__(self, f.name, self.check_value(f.name, getattr(self, f.name)))
            except ParameterError as exc:
                problems.append(str(exc))
        if not problems:  # the matrix rules need every entry
            problems = matrix_problems(self)
        if problems:
            raise ParameterError("; ".join(problems))

    @staticmethod
    def check_value(name: str, value: Any) -> float:
        """``value`` for the parameter ``name`` checked against the rules of :data:`VEHICLE_RULES`
        on that parameter alone (the rules on the mass and damping matrices involve several and
        are checked by the whole set); returns it as a float. Raises :class:`ParameterError`
        naming the parameter and its valid range."""
        return _check_alone(VEHICLE_RULES, name, value)

    # -- derived matrices ---------------------------------------------------------------
    #
    # M_RB, M_A, M and D_L are block-diagonal under the DOF permutation (u), (p), (v, r),
    # (w, q): the test couplings are the only off-diagonal entries a parameter set can hold.
    # The ``*_entries`` methods give the entries on those blocks as plain floats (the form the
    # plant and the controller compute with, without numpy); the ``*_matrix`` methods give the
    # full 6 x 6 numpy arrays.

    def rigid_body_mass_entries(self) -> dict[tuple[int, int], float]:
        """M_RB = diag(m, m, m, I_x, I_y, I_z) (origin at the CG), on :data:`BLOCK_ENTRIES`."""
        diagonal = (self.m, self.m, self.m, self.I_x, self.I_y, self.I_z)
        return {(i, j): diagonal[i] if i == j else 0.0 for i, j in BLOCK_ENTRIES}

    def added_mass_entries(self) -> dict[tuple[int, int], float]:
        """M_A = -[added mass derivatives], with the test couplings off the diagonal."""
        return _entries(
            (self.X_udot, self.Y_vdot, self.Z_wdot, self.K_pdot, self.M_qdot, self.N_rdot),
            self.Y_rdot, self.N_vdot, self.Z_qdot, self.M_wdot,
        )

    def mass_entries(self) -> dict[tuple[int, int], float]:
        """M = M_RB + M_A (Eq. 3), on :data:`BLOCK_ENTRIES`."""
        rigid, added = self.rigid_body_mass_entries(), self.added_mass_entries()
        return {ij: rigid[ij] + added[ij] for ij in BLOCK_ENTRIES}

    def linear_damping_entries(self) -> dict[tuple[int, int], float]:
        """D_L = -[linear damping derivatives], with the test couplings off the diagonal."""
        return _entries((self.X_u, self.Y_v, self.Z_w, self.K_p, self.M_q, self.N_r), self.Y_r, self.N_v, self.Z_q, self.M_w)

    def quadratic_damping_coefficients(self) -> tuple[float, float, float, float, float, float]:
        """The six coefficients d_i >= 0 of D_NL = diag(d_i |nu_i|)."""
        return (-self.X_uu, -self.Y_vv, -self.Z_ww, -self.K_pp, -self.M_qq, -self.N_rr)

    def rigid_body_mass_matrix(self) -> np.ndarray:
        """M_RB as a 6 x 6 array."""
        return _matrix(self.rigid_body_mass_entries())

    def added_mass_matrix(self) -> np.ndarray:
        """M_A as a 6 x 6 array."""
        return _matrix(self.added_mass_entries())

    def mass_matrix(self) -> np.ndarray:
        """M = M_RB + M_A as a 6 x 6 array."""
        return self.rigid_body_mass_matrix() + self.added_mass_matrix()

    def linear_damping_matrix(self) -> np.ndarray:
        """D_L as a 6 x 6 array."""
        return _matrix(self.linear_damping_entries())

    def quadratic_damping(self) -> np.ndarray:
        """The six coefficients d_i >= 0 of D_NL = diag(d_i |nu_i|), as an array."""
        import numpy as np  # deferred: the list-based hot path (the FMUs' runtime) runs without numpy

        return np.array(self.quadratic_damping_coefficients())

    # -- variants -----------------------------------------------------------------------

    def replace(self, **changes: float) -> "VehicleParameters":
        """A copy with some fields changed (validated like a new parameter set)."""
        unknown = sorted(set(changes) - set(parameter_names()))
        if unknown:
            raise ParameterError(f"unknown vehicle parameter(s) {unknown}; valid names: {list(parameter_names())}")
        return dataclasses.replace(self, **changes)

    def with_couplings(self, scale: float = 1.0) -> "VehicleParameters":
        """The axisymmetric off-diagonal test couplings, multiplied by ``scale``.

        M_A(2,6) = M_A(6,2) = 20, M_A(3,5) = M_A(5,3) = -20; D(2,6) = -30, D(6,2) = 40,
        D(3,5) = 30, D(5,3) = -40 (1-based indices).
        """
        return self.replace(**{k: v * scale for k, v in COUPLINGS.items()})

    def diagonal(self) -> "VehicleParameters":
        """The same vehicle with every off-diagonal coupling removed."""
        return self.replace(**{k: 0.0 for k in COUPLINGS})

    @property
    def is_diagonal(self) -> bool:
        return all(getattr(self, k) == 0.0 for k in COUPLINGS)

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def _entries(diagonal: tuple[float, ...], c15: float, c51: float, c24: float, c42: float) -> dict[tuple[int, int], float]:
    """-[derivatives] on :data:`BLOCK_ENTRIES`: the diagonal ones, and (1, 5), (5, 1), (2, 4), (4, 2)."""
    off = {(1, 5): c15, (5, 1): c51, (2, 4): c24, (4, 2): c42}
    return {(i, j): -(diagonal[i] if i == j else off[i, j]) for i, j in BLOCK_ENTRIES}


def _matrix(entries: dict[tuple[int, int], float]) -> np.ndarray:
    """The 6 x 6 array with ``entries`` and zeros elsewhere."""
    import numpy as np

    A = np.zeros((6, 6))
    for (i, j), x in entries.items():
        A[i, j] = x
    return A


def smallest_eigenvalue(entries: dict[tuple[int, int], float]) -> float:
    """The smallest eigenvalue of the symmetric part of the block-diagonal matrix ``entries``
    (on :data:`BLOCK_ENTRIES`), from the closed form of each block."""
    lowest = min(entries[0, 0], entries[3, 3])
    for i, j in PAIRS:
        a, d, b = entries[i, i], entries[j, j], 0.5 * (entries[i, j] + entries[j, i])
        mean, radius = 0.5 * (a + d), math.hypot(0.5 * (a - d), b)
        # the larger root, then the smaller as det / larger (no cancellation when it is small)
        high = mean + radius
        low = (a * d - b * b) / high if high > 0.0 else mean - radius
        lowest = min(lowest, low)
    return lowest


# -- validity rules ---------------------------------------------------------------------
#
# The one statement of what a plant parameter set must satisfy: the Python checks below and
# the C plant's rule header (generated from these tables by the native plant's builder) both
# read it, rule by rule, in this order, with the same method (the closed-form smallest
# eigenvalue of each block).

FINITE = "finite"  #: each parameter is a finite number
POSITIVE = "positive"  #: each parameter is > 0 (a finite one)
NOT_POSITIVE = "not_positive"  #: each parameter is <= 0 (a finite one)
FINITE_POSITIVE = "finite_positive"  #: each parameter is a finite number > 0
BOOLEAN = "boolean"  #: each parameter is a Boolean (a type the C plant's Booleans always have)
SYMMETRIC = "symmetric"  #: the matrix equals its transpose to ``tolerance`` times max(1, max |entry|)
POSITIVE_DEFINITE = "positive_definite"  #: the matrix's smallest eigenvalue is > 0
#: the smallest eigenvalue of the matrix's symmetric part is >= -``tolerance`` times max(1, max |entry|)
POSITIVE_SEMIDEFINITE = "positive_semidefinite"
#: with the Boolean ``condition`` true, each parameter (of the initial state) is 0
ZERO_WHEN = "zero_when"

#: The kinds that constrain each parameter alone; the others, a matrix of the whole set.
PER_VALUE = (FINITE, POSITIVE, NOT_POSITIVE, FINITE_POSITIVE, BOOLEAN)

#: The matrices the matrix rules are about: the name of the method giving their entries.
MATRICES = {"mass": "mass_entries", "linear_damping": "linear_damping_entries"}


@dataclass(frozen=True)
class Rule:
    """One validity rule: ``kind`` (a constant above) of the parameters ``names`` (of
    ``matrix``, a key of :data:`MATRICES`, for the matrix rules), and the text of a violation,
    with ``{name}`` and ``{value}`` (a per-value rule), ``{values}`` (``name=value, ...``),
    ``{smallest}`` (the smallest eigenvalue, 6 significant digits) or ``{names}``/``{values}``
    joined by "and" (:data:`ZERO_WHEN`) filled in, in that order."""

    kind: str
    names: tuple[str, ...]
    message: str
    matrix: str = ""
    tolerance: float = 0.0
    condition: str = ""  # the Boolean parameter of a ZERO_WHEN rule


def _vehicle_names() -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(VehicleParameters))


#: The rules of :class:`VehicleParameters`. A matrix rule is checked once every parameter
#: passes its own rules, and only while the rules before it on the same matrix hold.
VEHICLE_RULES = (
    Rule(FINITE, _vehicle_names(), "vehicle parameter {name} must be a finite number, got {value}"),
    Rule(POSITIVE, ("m", "I_x", "I_y", "I_z"), "vehicle parameter {name} must be > 0, got {value}"),
    Rule(NOT_POSITIVE, ("X_uu", "Y_vv", "Z_ww", "K_pp", "M_qq", "N_rr"),
         "vehicle parameter {name} must be <= 0 (a positive quadratic damping derivative generates energy), "
         "got {value}"),
    Rule(SYMMETRIC, ("Y_rdot", "N_vdot", "Z_qdot", "M_wdot"),
         "the mass matrix must be symmetric: added mass couplings must satisfy Y_rdot == N_vdot and "
         "Z_qdot == M_wdot, got {values}", matrix="mass", tolerance=1e-9),
    Rule(POSITIVE_DEFINITE, (), "the mass matrix M = M_RB + M_A must be positive definite; its smallest "
         "eigenvalue is {smallest} (check m, I_x, I_y, I_z and the added mass derivatives X_udot ... N_rdot)",
         matrix="mass"),
    Rule(POSITIVE_SEMIDEFINITE, (), "the linear damping matrix must be positive semidefinite (damping that "
         "generates energy); the smallest eigenvalue of its symmetric part is {smallest} (check X_u ... N_r and "
         "the couplings Y_r, N_v, Z_q, M_w)", matrix="linear_damping", tolerance=1e-12),
)

#: The rules of :class:`PlantSettings`.
SETTING_RULES = (
    Rule(BOOLEAN, ("five_dof",), "plant setting {name} must be a Boolean, got {value}"),
    Rule(FINITE_POSITIVE, ("max_substep",), "plant setting {name} must be a finite number > 0 s, got {value}"),
    Rule(FINITE_POSITIVE, ("max_substeps",), "plant setting {name} must be a finite number > 0, got {value}"),
)

#: The refusal of a step that needs more RK4 substeps than the plant setting ``max_substeps``
#: allows (the Python and the C plant; the fields are filled with numbers as text).
SUBSTEP_LIMIT_MESSAGE = ("a step of h = {h} s needs {n} RK4 substeps of max_substep = {max_substep} s, more than "
                         "max_substeps = {limit} (raise the plant setting max_substeps, or max_substep, to take it)")

#: The rules of the plant's initial state x0 = [eta0, nu0], by index into x0 (their names
#: are the interface's); ``condition`` names a plant setting.
INITIAL_STATE_RULES = (
    Rule(FINITE, tuple(str(i) for i in range(12)), "initial state {name} must be a finite number, got {value}"),
    Rule(ZERO_WHEN, ("3", "9"), "with five_dof = true, {names} must be 0 (got {values})", condition="five_dof"),
)


def _violates(kind: str, value: Any) -> bool:
    if kind == BOOLEAN:
        numpy = sys.modules.get("numpy")  # a numpy Boolean can only come from a loaded numpy
        return not (isinstance(value, bool) or (numpy is not None and isinstance(value, numpy.bool_)))
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return kind in (FINITE, FINITE_POSITIVE)
    return (kind == POSITIVE and value <= 0.0) or (kind == NOT_POSITIVE and value > 0.0) or (
        kind == FINITE_POSITIVE and value <= 0.0)


def _check_alone(rules: tuple[Rule, ...], name: str, value: Any) -> Any:
    """``value`` of ``name`` after the per-value rules on it (a float, or a bool for
    :data:`BOOLEAN`); raises :class:`ParameterError` with the first rule it breaks."""
    for rule in rules:
        if rule.kind in PER_VALUE and name in rule.names:
            if _violates(rule.kind, value):
                raise ParameterError(rule.message.format(name=name, value=repr(value)))
            value = bool(value) if rule.kind == BOOLEAN else float(value)  # the later rules see a float
    return value


def matrix_problems(parameters: VehicleParameters) -> list[str]:
    """The violated matrix rules of :data:`VEHICLE_RULES` (every parameter finite), as messages."""
    problems, broken = [], set()
    for rule in VEHICLE_RULES:
        if rule.kind in PER_VALUE or rule.matrix in broken:
            continue
        entries = getattr(parameters, MATRICES[rule.matrix])()
        scale = rule.tolerance * max(1.0, max(abs(x) for x in entries.values()))
        if rule.kind == SYMMETRIC:
            bad = any(abs(entries[i, j] - entries[j, i]) > scale for i, j in PAIRS)
            text = rule.message.format(values=", ".join(f"{n}={getattr(parameters, n)}" for n in rule.names))
        else:
            smallest = smallest_eigenvalue(entries)
            bad = smallest <= 0.0 if rule.kind == POSITIVE_DEFINITE else smallest < -scale
            text = rule.message.format(smallest=f"{smallest:.6g}")
        if bad:
            problems.append(text)
            broken.add(rule.matrix)
    return problems


def check_initial_state(index: int, name: str, value: Any) -> float:
    """``value`` of the initial-state component ``index`` of x0 (the parameter ``name``) after
    the per-value rules of :data:`INITIAL_STATE_RULES`; raises :class:`ParameterError`."""
    rules = tuple(dataclasses.replace(rule, names=(name,)) for rule in INITIAL_STATE_RULES
                  if rule.kind in PER_VALUE and str(index) in rule.names)
    return _check_alone(rules, name, value)


def initial_state_problems(x0: Sequence[Any], settings: Mapping[str, Any], names: Sequence[str]) -> list[str]:
    """The violated rules of :data:`INITIAL_STATE_RULES` for ``x0`` (12 values) under the plant
    ``settings`` ({name: value}), named by ``names`` (the 12 initial-state parameter names)."""
    problems = []
    for rule in INITIAL_STATE_RULES:
        indices = [int(i) for i in rule.names]
        if rule.kind == FINITE:
            problems += [rule.message.format(name=names[i], value=repr(x0[i])) for i in indices
                         if _violates(FINITE, x0[i])]
        elif rule.kind == ZERO_WHEN and settings[rule.condition] and any(x0[i] != 0.0 for i in indices):
            problems.append(rule.message.format(names=" and ".join(names[i] for i in indices),
                                                values=" and ".join(str(x0[i]) for i in indices)))
    return problems


def parameter_names() -> tuple[str, ...]:
    return tables.names(VehicleParameters)


def parameter_table() -> tuple[tuple[str, float, str, str], ...]:
    """(name, default, unit, description) of every vehicle parameter, in declaration order."""
    return tables.table(VehicleParameters)


#: The test couplings at scale 1, as derivative values (M_A = -derivative).
COUPLINGS: dict[str, float] = {
    "Y_rdot": -20.0, "N_vdot": -20.0, "Z_qdot": 20.0, "M_wdot": 20.0,
    "Y_r": 30.0, "N_v": -40.0, "Z_q": -30.0, "M_w": 40.0,
}

#: The canonical vehicle: the derivative columns of Table 1.
CANONICAL = VehicleParameters()

#: The lambda column of Table 1 used as added masses (lambda_1 ... lambda_6 = 13, 255, 255, 2.6, 86, 86).
LAMBDA = CANONICAL.replace(X_udot=-13.0, Y_vdot=-255.0, Z_wdot=-255.0, K_pdot=-2.6, M_qdot=-86.0, N_rdot=-86.0)

#: Named variants of the vehicle parameters.
VARIANTS: dict[str, VehicleParameters] = {"canonical": CANONICAL, "lambda": LAMBDA}


def vehicle_variant(name: str) -> VehicleParameters:
    """The vehicle parameter set called ``name`` (``canonical`` or ``lambda``)."""
    try:
        return VARIANTS[name]
    except KeyError:
        raise ParameterError(f"unknown vehicle variant {name!r}; valid names: {sorted(VARIANTS)}") from None


@dataclass(frozen=True)
class PlantSettings:
    """How the plant is simulated: the 5-DOF switch (phi = p = 0), the internal RK4 substep and the
    most substeps a step may take (a bound on the work of one step: ``SUBSTEP_LIMIT_MESSAGE``)."""

    five_dof: bool = _p(False, "", "5-DOF reduction: impose phi = p = 0")
    max_substep: float = _p(0.05, "s", "longest internal RK4 substep; a step h uses ceil(h/max_substep) equal substeps")
    max_substeps: float = _p(100000.0, "", "most RK4 substeps one step may take (a step needing more is refused)")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, self.check_value(f.name, getattr(self, f.name)))

    @staticmethod
    def check_value(name: str, value: Any) -> Any:
        """``value`` for the setting ``name`` checked against its rules in :data:`SETTING_RULES`
        (a Boolean, or a float); raises :class:`ParameterError` naming the setting and its valid
        range."""
        return _check_alone(SETTING_RULES, name, value)


def settings_table() -> tuple[tuple[str, Any, str, str], ...]:
    """(name, default, unit, description) of every plant setting."""
    return tables.table(PlantSettings)
