"""Fossen's 6-DOF marine-vehicle model, symbolic: M, C(nu), D(nu), g(eta), J(eta) (thesis eq. 2.5).

The equations of motion are

    M nu_dot + C(nu) nu + D(nu) nu + g(eta) = tau + tau_E,    eta_dot = J(eta) nu,

with M = M_RB + M_A and C = C_RB + C_A.  Parameters use SNAME names.  The catalog's added-mass
and damping derivatives are diagonal (X_udot, ..., N_rdot and X_u, ..., N_r);
:func:`equations_from_matrices` takes full M_RB, M_A and D (the cross terms a real hull has,
Y_rdot, N_v, ...), which is what vehicle files use.  C_RB(nu) and C_A(nu) come from M_RB and M_A
by the same skew-symmetric parametrisation in both cases.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import sympy as sp

from modelgen.errors import ModelgenError

# -- symbols (ordering is part of the public contract) ---------------------------------------
POSITION_NAMES = ("x", "y", "z", "phi", "theta", "psi")
VELOCITY_NAMES = ("u", "v", "w", "p", "q", "r")
FORCE_NAMES = ("X", "Y", "Z", "K", "M", "N")
ENVIRONMENT_NAMES = tuple(f"tau_E{i}" for i in range(1, 7))

SNAME_PARAMETER_NAMES = (
    "m", "xg", "yg", "zg", "Ix", "Iy", "Iz", "Ixy", "Ixz", "Iyz",
    "X_udot", "Y_vdot", "Z_wdot", "K_pdot", "M_qdot", "N_rdot",
    "X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r",
    "W", "B", "xb", "yb", "zb",
)  # fmt: skip
#: The ocean current's parameters (docs/vehicle.md, "Currents"): its speed V_c, the azimuth
#: beta_c it flows toward and its vertical angle alpha_c (Fossen 2011 section 8.3).
CURRENT_NAMES = ("V_c", "beta_c", "alpha_c")
#: The current's body-frame linear velocity nu_c = [u_c, v_c, w_c]: symbols of their own in the
#: equations, so that the reductions act on nu_r = nu - nu_c, replaced by R(eta)^T v_c^n last.
CURRENT_VELOCITY_NAMES = ("u_c", "v_c", "w_c")
#: Quadratic damping coefficients: X_uu multiplies u|u| (SNAME X_{u|u|}), and so on.
QUADRATIC_DAMPING_NAMES = ("X_uu", "Y_vv", "Z_ww", "K_pp", "M_qq", "N_rr")

UNITS: dict[str, str] = {
    **{n: "m" for n in ("x", "y", "z")},
    **{n: "rad" for n in ("phi", "theta", "psi")},
    **{n: "m/s" for n in ("u", "v", "w")},
    **{n: "rad/s" for n in ("p", "q", "r")},
    **{n: "N" for n in ("X", "Y", "Z", "tau_E1", "tau_E2", "tau_E3")},
    **{n: "N m" for n in ("K", "M", "N", "tau_E4", "tau_E5", "tau_E6")},
    "m": "kg",
    **{n: "m" for n in ("xg", "yg", "zg", "xb", "yb", "zb")},
    **{n: "kg m^2" for n in ("Ix", "Iy", "Iz", "Ixy", "Ixz", "Iyz")},
    **{n: "kg" for n in ("X_udot", "Y_vdot", "Z_wdot")},
    **{n: "kg m^2" for n in ("K_pdot", "M_qdot", "N_rdot")},
    **{n: "kg/s" for n in ("X_u", "Y_v", "Z_w")},
    **{n: "kg m^2/s" for n in ("K_p", "M_q", "N_r")},
    **{n: "kg/m" for n in ("X_uu", "Y_vv", "Z_ww")},
    **{n: "kg m^2" for n in ("K_pp", "M_qq", "N_rr")},
    "W": "N",
    "B": "N",
    "V_c": "m/s",
    "beta_c": "rad",
    "alpha_c": "rad",
    **{n: "m/s" for n in CURRENT_VELOCITY_NAMES},
}


def added_mass_name(i: int, j: int) -> str:
    """The SNAME name of M_A[i, j] = -(that derivative): X_udot on the diagonal, Y_rdot off it."""
    return f"{FORCE_NAMES[i]}_{VELOCITY_NAMES[j]}dot"


def damping_name(i: int, j: int) -> str:
    """The SNAME name of D_l[i, j] = -(that derivative): X_u on the diagonal, N_v off it."""
    return f"{FORCE_NAMES[i]}_{VELOCITY_NAMES[j]}"


def _block_unit(i: int, j: int, units: tuple[str, str, str]) -> str:
    """A 6x6 entry's unit from its block: translation-translation, coupling, rotation-rotation."""
    return units[(i >= 3) + (j >= 3)]


#: Off-diagonal added-mass (upper triangle, M_A is symmetric) and damping derivatives: the cross
#: terms of a real hull.  The catalog has none; vehicle files add those they give as non-zero.
CROSS_TERM_NAMES = tuple(
    added_mass_name(i, j) for i in range(6) for j in range(i + 1, 6)
) + tuple(damping_name(i, j) for i in range(6) for j in range(6) if i != j)
ADDED_MASS_UNITS = ("kg", "kg m", "kg m^2")
DAMPING_UNITS = ("kg/s", "kg m/s", "kg m^2/s")
UNITS.update({added_mass_name(i, j): _block_unit(i, j, ADDED_MASS_UNITS)
              for i in range(6) for j in range(6)})  # fmt: skip
UNITS.update({damping_name(i, j): _block_unit(i, j, DAMPING_UNITS)
              for i in range(6) for j in range(6)})  # fmt: skip


def quadratic_name(i: int, j: int, k: int, absolute: bool = True) -> str:
    """The parameter name of force i's coefficient of nu_j |nu_k| (``absolute``) or nu_j nu_k.

    SNAME writes them Y_{v|v|}, Y_{v|r|}, Y_{uv}; identifiers cannot hold bars, so
    nu_j |nu_j| is ``Y_vv`` (the catalog's X_uu, ..., N_rr), nu_j |nu_k| is ``Y_vabsr`` and the
    product nu_j nu_k (j != k, a lift term such as Prestero's Y_uv) is named in velocity order.
    """
    force, a, b = FORCE_NAMES[i], VELOCITY_NAMES[j], VELOCITY_NAMES[k]
    if absolute:
        return f"{force}_{a}{a}" if j == k else f"{force}_{a}abs{b}"
    if j == k:
        raise ValueError("a product nu_j nu_j is not a quadratic-damping term (use nu_j |nu_j|)")
    first, second = sorted((j, k))
    return f"{force}_{VELOCITY_NAMES[first]}{VELOCITY_NAMES[second]}"


#: The unit of a force (row i: N or N m) per velocity (column j: m/s or rad/s), in kg, m, s.
_FORCE_DIM = ((1, 1, -2),) * 3 + ((1, 2, -2),) * 3
_VELOCITY_DIM = ((0, 1, -1),) * 3 + ((0, 0, -1),) * 3


def _unit_text(dim: tuple[int, ...]) -> str:
    parts = [(n, e) for n, e in zip(("kg", "m", "s"), dim, strict=True) if e]
    up = " ".join(n if e == 1 else f"{n}^{e}" for n, e in parts if e > 0) or "1"
    down = " ".join(n if e == -1 else f"{n}^{-e}" for n, e in parts if e < 0)
    return f"{up}/{down}" if down else up


def derivative_unit(i: int, *over: int, acceleration: bool = False) -> str:
    """The SI unit of force i per the product of the velocities ``over`` (per an acceleration of
    ``over[0]`` with ``acceleration``): kg/m for Y_{v|v|}, kg m for N_{rdot}, ... (rad = 1)."""
    dim = list(_FORCE_DIM[i])
    for j in over:
        for n in range(3):
            dim[n] -= _VELOCITY_DIM[j][n]
    if acceleration:
        dim[2] += 1
    return _unit_text(tuple(dim))


#: Quadratic terms other than the six nu_i |nu_i| of force i: cross-flow cross terms (N_vv),
#: |nu_k| factors (Y_vabsr) and lift products (Y_uv).  A1 removes them with the quadratic
#: damping, A2 with the cross terms.
QUADRATIC_CROSS_NAMES = tuple(
    sorted(
        (
            {quadratic_name(i, j, k) for i in range(6) for j in range(6) for k in range(6)}
            | {quadratic_name(i, j, k, False) for i in range(6) for j in range(6)
               for k in range(6) if j != k}
        )
        - set(QUADRATIC_DAMPING_NAMES)
    )
)  # fmt: skip
UNITS.update({quadratic_name(i, j, k): derivative_unit(i, j, k)
              for i in range(6) for j in range(6) for k in range(6)})  # fmt: skip
UNITS.update({quadratic_name(i, j, k, False): derivative_unit(i, j, k)
              for i in range(6) for j in range(6) for k in range(6) if j != k})  # fmt: skip


def _symbols(names: tuple[str, ...]) -> tuple[sp.Symbol, ...]:
    return tuple(sp.Symbol(n, real=True) for n in names)


def symbol(name: str) -> sp.Symbol:
    """The real symbol modelgen uses for ``name`` (all model symbols are real)."""
    return sp.Symbol(name, real=True)


ETA = _symbols(POSITION_NAMES)
NU = _symbols(VELOCITY_NAMES)
TAU = _symbols(FORCE_NAMES)
TAU_E = _symbols(ENVIRONMENT_NAMES)
SNAME = _symbols(SNAME_PARAMETER_NAMES)
QUADRATIC = _symbols(QUADRATIC_DAMPING_NAMES)
CROSS_TERMS = _symbols(CROSS_TERM_NAMES)
QUADRATIC_CROSS_TERMS = _symbols(QUADRATIC_CROSS_NAMES)
CURRENT = _symbols(CURRENT_NAMES)
CURRENT_VELOCITY = _symbols(CURRENT_VELOCITY_NAMES)
P = {s.name: s for s in (*SNAME, *QUADRATIC, *CROSS_TERMS, *QUADRATIC_CROSS_TERMS, *CURRENT)}


# -- kinematics (thesis section 2.3) -----------------------------------------------------------
def skew(a) -> sp.Matrix:
    """The cross-product matrix S(a), with S(a) b = a x b."""
    a1, a2, a3 = list(a)
    return sp.Matrix([[0, -a3, a2], [a3, 0, -a1], [-a2, a1, 0]])


def rotation_zyx(phi, theta, psi) -> sp.Matrix:
    """R_zyx = R_z(psi) R_y(theta) R_x(phi), body to earth (the matrix printed in section 2.3)."""
    cf, sf, ct, st, cp, spsi = (
        sp.cos(phi), sp.sin(phi), sp.cos(theta), sp.sin(theta), sp.cos(psi), sp.sin(psi),
    )  # fmt: skip
    return sp.Matrix(
        [
            [ct * cp, sf * st * cp - cf * spsi, cf * st * cp + sf * spsi],
            [ct * spsi, cf * cp + sf * st * spsi, cf * st * spsi - sf * cp],
            [-st, ct * sf, cf * ct],
        ]
    )


def attitude_transform_zyx(phi, theta) -> sp.Matrix:
    """T_zyx, mapping body angular rates [p, q, r] to Euler-angle rates (section 2.3)."""
    cf, sf, ct, tt = sp.cos(phi), sp.sin(phi), sp.cos(theta), sp.tan(theta)
    return sp.Matrix([[1, sf * tt, cf * tt], [0, cf, -sf], [0, sf / ct, cf / ct]])


def velocity_transform(eta=ETA) -> sp.Matrix:
    """J(eta) = diag(R_zyx, T_zyx), so that eta_dot = J(eta) nu."""
    _, _, _, phi, theta, psi = eta
    return sp.diag(rotation_zyx(phi, theta, psi), attitude_transform_zyx(phi, theta))


# -- kinetics -----------------------------------------------------------------------------------
def inertia_tensor() -> sp.Matrix:
    """I_o about the body origin, with Fossen's sign convention for the products of inertia."""
    Ix, Iy, Iz, Ixy, Ixz, Iyz = (P[n] for n in ("Ix", "Iy", "Iz", "Ixy", "Ixz", "Iyz"))
    return sp.Matrix([[Ix, -Ixy, -Ixz], [-Ixy, Iy, -Iyz], [-Ixz, -Iyz, Iz]])


def rigid_body_mass() -> sp.Matrix:
    """M_RB = [[m I, -m S(r_G)], [m S(r_G), I_o]]."""
    m = P["m"]
    S = skew((P["xg"], P["yg"], P["zg"]))
    # joined directly: the same matrix as sp.BlockMatrix(...).as_explicit(), which took 20 ms of
    # every vehicle file read (the parser fuzz tests read thousands)
    return (m * sp.eye(3)).row_join(-m * S).col_join((m * S).row_join(inertia_tensor()))


def added_mass() -> sp.Matrix:
    """M_A = -diag(X_udot, Y_vdot, Z_wdot, K_pdot, M_qdot, N_rdot) (diagonal added mass)."""
    names = ("X_udot", "Y_vdot", "Z_wdot", "K_pdot", "M_qdot", "N_rdot")
    return -sp.diag(*(P[n] for n in names))


def coriolis_from_mass(M: sp.Matrix, nu=NU) -> sp.Matrix:
    """Fossen's skew-symmetric C(nu) for a full 6x6 mass matrix M (the parametrisation of gnc.m2c).

    With M = [[M11, M12], [M21, M22]] (symmetrised) and nu = [nu1; nu2],

        C(nu) = [[0, -S(M11 nu1 + M12 nu2)], [-S(M11 nu1 + M12 nu2), -S(M21 nu1 + M22 nu2)]]

    (Fossen 2011, Theorem 3.2; Sagatun and Fossen 1991).  It serves both C_RB(nu) from M_RB and
    C_A(nu) from M_A, for full or diagonal matrices alike; C(nu) nu is then Kirchhoff's
    Coriolis-centripetal force of the kinetic energy nu^T M nu / 2.
    """
    Ms = (M + M.T) / 2
    nu1, nu2 = sp.Matrix(nu[:3]), sp.Matrix(nu[3:])
    dt_dnu1 = Ms[:3, :3] * nu1 + Ms[:3, 3:] * nu2
    dt_dnu2 = Ms[3:, :3] * nu1 + Ms[3:, 3:] * nu2
    Z = sp.zeros(3, 3)
    return sp.Matrix(sp.BlockMatrix([[Z, -skew(dt_dnu1)], [-skew(dt_dnu1), -skew(dt_dnu2)]]))


def damping(nu=NU, quadratic: bool = False) -> sp.Matrix:
    """D(nu) = -diag(X_u, ..., N_r) - diag(X_uu |u|, ..., N_rr |r|); linear unless ``quadratic``."""
    linear = ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r")
    D = -sp.diag(*(P[n] for n in linear))
    if quadratic:
        D = D - sp.diag(
            *(P[n] * sp.Abs(v) for n, v in zip(QUADRATIC_DAMPING_NAMES, nu, strict=True))
        )
    return D


def restoring_forces(eta=ETA) -> sp.Matrix:
    """g(eta) from weight W at r_G and buoyancy B at r_B (Fossen 2002, eq. 4.6)."""
    _, _, _, phi, theta, _ = eta
    W, B = P["W"], P["B"]
    xg, yg, zg, xb, yb, zb = (P[n] for n in ("xg", "yg", "zg", "xb", "yb", "zb"))
    cf, sf, ct, st = sp.cos(phi), sp.sin(phi), sp.cos(theta), sp.sin(theta)
    return sp.Matrix(
        [
            (W - B) * st,
            -(W - B) * ct * sf,
            -(W - B) * ct * cf,
            -(yg * W - yb * B) * ct * cf + (zg * W - zb * B) * ct * sf,
            (zg * W - zb * B) * st + (xg * W - xb * B) * ct * cf,
            -(xg * W - xb * B) * ct * sf - (yg * W - yb * B) * st,
        ]
    )


# -- the equations as data, so that reductions can act on them ---------------------------------
@dataclass(frozen=True)
class VehicleEquations:
    """Fossen's equations for a selection of degrees of freedom, before they become a Model.

    ``dofs`` indexes the kept degrees of freedom (0..5 = surge, sway, heave, roll, pitch, yaw);
    M, C, D, g are restricted to them, ``J`` maps the kept velocities to the kept position rates.
    ``inputs`` and ``disturbances`` say which components of tau and tau_E act.
    ``assumptions`` records the reductions applied, in order.
    """

    dofs: tuple[int, ...]
    M: sp.ImmutableMatrix
    C: sp.ImmutableMatrix
    D: sp.ImmutableMatrix
    g: sp.ImmutableMatrix
    J: sp.ImmutableMatrix
    inputs: tuple[int, ...]
    disturbances: tuple[int, ...]
    assumptions: tuple[str, ...] = ()
    #: The current form ("general" or "horizontal", modelgen.model.current) or None (still
    #: water).  With one, C and D are written in nu_r = nu - nu_c, ``nu_c`` is [u_c, v_c, w_c]
    #: in eta and the current's parameters and ``nu_c_dot`` its body-frame rate (kept DOFs).
    current: str | None = None
    nu_c: sp.ImmutableMatrix | None = None
    nu_c_dot: sp.ImmutableMatrix | None = None

    @property
    def eta(self) -> tuple[sp.Symbol, ...]:
        return tuple(ETA[i] for i in self.dofs)

    @property
    def nu(self) -> tuple[sp.Symbol, ...]:
        return tuple(NU[i] for i in self.dofs)

    @property
    def tau(self) -> sp.Matrix:
        """Generalised forces on the kept DOFs: actuated components are symbols, others zero."""
        return sp.Matrix([TAU[i] if i in self.inputs else 0 for i in self.dofs])

    @property
    def tau_env(self) -> sp.Matrix:
        return sp.Matrix([TAU_E[i] if i in self.disturbances else 0 for i in self.dofs])

    def substitute(self, subs: dict, assumption: str | None = None) -> VehicleEquations:
        """All matrices with ``subs`` applied (symbols set to values or expressions)."""

        def s(mat):
            return sp.ImmutableMatrix(mat.xreplace(subs))

        def maybe(mat):
            return None if mat is None else s(mat)

        return replace(
            self,
            M=s(self.M), C=s(self.C), D=s(self.D), g=s(self.g), J=s(self.J),
            nu_c=maybe(self.nu_c), nu_c_dot=maybe(self.nu_c_dot),
            assumptions=self.assumptions + ((assumption,) if assumption else ()),
        )  # fmt: skip

    def relative_velocity(self) -> sp.Matrix:
        """nu_r = nu - nu_c over the kept DOFs (nu itself in still water); the current has no
        angular part (irrotational)."""
        nu = sp.Matrix(self.nu)
        if self.current is None:
            return nu
        return nu - sp.Matrix([CURRENT_VELOCITY[i] if i < 3 else 0 for i in self.dofs])

    def current_values(self) -> dict[sp.Symbol, sp.Expr]:
        """u_c, v_c, w_c -> their expressions in eta and the current's parameters ({} if none)."""
        if self.nu_c is None:
            return {}
        return dict(zip(CURRENT_VELOCITY, self.nu_c, strict=True))

    def nu_dot(self) -> sp.Matrix:
        """Body-frame accelerations M^-1 (tau + tau_E - C(nu) nu - D(nu) nu - g(eta)).

        Under a current, nu_dot = nu_c_dot + M^-1 (tau + tau_E - C(nu_r) nu_r - D(nu_r) nu_r - g):
        Fossen's relative-velocity form with the rigid-body terms in nu_r (Property 10.1,
        docs/vehicle.md "Currents").
        """
        nu_r = self.relative_velocity()
        forcing = self.tau + self.tau_env - self.C * nu_r - self.D * nu_r - self.g
        rates = _solve_mass(sp.Matrix(self.M), forcing)
        if self.nu_c_dot is None:
            return rates
        return (rates + sp.Matrix(self.nu_c_dot)).xreplace(self.current_values())


def _solve_mass(M: sp.Matrix, b: sp.Matrix) -> sp.Matrix:
    """M^-1 b, exploiting a diagonal M (every reduced model) and falling back to blocks, then LU
    (a full numeric M, as a vehicle file with cross terms gives)."""
    if M.is_diagonal():
        return sp.Matrix([b[i] / M[i, i] for i in range(M.rows)])
    if M.rows == 6:
        # Fossen's M has a diagonal translational block (the added mass is diagonal here), so
        # the Schur complement of that block is a 3x3 inverse instead of a 6x6 one.
        A, Bm, Cm, Dm = M[:3, :3], M[:3, 3:], M[3:, :3], M[3:, 3:]
        if A.is_diagonal():
            Ainv = sp.diag(*(1 / A[i, i] for i in range(3)))
            S = Dm - Cm * Ainv * Bm
            Sinv = _inverse_3x3(S)
            top = Ainv * b[:3, :] - Ainv * Bm * (Sinv * (b[3:, :] - Cm * (Ainv * b[:3, :])))
            bottom = Sinv * (b[3:, :] - Cm * (Ainv * b[:3, :]))
            return sp.Matrix.vstack(top, bottom)
    return M.LUsolve(b)


def _inverse_3x3(S: sp.Matrix) -> sp.Matrix:
    """S^-1 as adjugate / determinant by cofactors, left unsimplified. Exact; sympy's own
    ``det``/``adjugate`` cancel through polynomial arithmetic, which took 20 s of the 22 s
    derivation of fossen_6dof and left its generated prepare at 2,274 operations (312 now)."""

    def cofactor(i: int, j: int) -> sp.Expr:
        (r0, r1), (c0, c1) = ([k for k in range(3) if k != i], [k for k in range(3) if k != j])
        minor = S[r0, c0] * S[r1, c1] - S[r0, c1] * S[r1, c0]
        return minor if (i + j) % 2 == 0 else -minor

    adj = sp.Matrix(3, 3, lambda i, j: cofactor(j, i))
    det = sum(S[0, j] * adj[j, 0] for j in range(3))
    return adj / det


#: The ``coriolis`` choices besides a list of C_A entries to drop: C_RB + C_A, C_RB alone, none.
CORIOLIS_CHOICES = ("full", "rigid-body", "none")
#: A coriolis choice: one of CORIOLIS_CHOICES, or the (row, column) entries of C_A to zero
#: (0-based, as numpy indexes; Fossen's simulator zeroes the Munk-moment entries this way).
Coriolis = str | tuple[tuple[int, int], ...]


def coriolis_matrix(M_RB: sp.MatrixBase, M_A: sp.MatrixBase, coriolis: Coriolis = "full"
                    ) -> sp.Matrix:  # fmt: skip
    """C(nu) = C_RB(nu) + C_A(nu) from :func:`coriolis_from_mass`, as ``coriolis`` chooses."""
    C_RB, C_A = coriolis_from_mass(M_RB), coriolis_from_mass(M_A)
    if coriolis == "full":
        return C_RB + C_A
    if coriolis == "rigid-body":
        return C_RB
    if coriolis == "none":
        return sp.zeros(6, 6)
    if isinstance(coriolis, str):
        raise ModelgenError(f"coriolis must be one of {', '.join(CORIOLIS_CHOICES)} or a list "
                            f"of C_A entries, got {coriolis!r}")  # fmt: skip
    C_A = sp.Matrix(C_A)
    for i, j in coriolis:
        C_A[i, j] = 0
    return C_RB + C_A


def equations_from_matrices(
    M_RB: sp.MatrixBase,
    M_A: sp.MatrixBase,
    D: sp.MatrixBase,
    g: sp.MatrixBase | None = None,
    assumptions: tuple[str, ...] = (),
    coriolis: Coriolis = "full",
) -> VehicleEquations:
    """The 6-DOF equations (thesis eq. 2.5) for full 6x6 M_RB, M_A and D(nu), all forces acting.

    C = C_RB(nu) + C_A(nu) from :func:`coriolis_matrix` (``coriolis`` drops terms); g defaults
    to Fossen's g(eta) of :func:`restoring_forces`, J(eta) is :func:`velocity_transform`.
    """
    for label, mat in (("M_RB", M_RB), ("M_A", M_A), ("D", D)):
        if mat.shape != (6, 6):
            raise ModelgenError(f"{label} must be 6x6, got {mat.shape[0]}x{mat.shape[1]}")
    if coriolis != "full":
        assumptions = (*assumptions, f"coriolis: {_coriolis_text(coriolis)}")
    return VehicleEquations(
        dofs=tuple(range(6)),
        M=sp.ImmutableMatrix(M_RB + M_A),
        C=sp.ImmutableMatrix(coriolis_matrix(M_RB, M_A, coriolis)),
        D=sp.ImmutableMatrix(D),
        g=sp.ImmutableMatrix(restoring_forces() if g is None else g),
        J=sp.ImmutableMatrix(velocity_transform()),
        inputs=tuple(range(6)),
        disturbances=tuple(range(6)),
        assumptions=assumptions,
    )


def fossen_equations(quadratic_damping: bool = False) -> VehicleEquations:
    """The full 6-DOF equations (2.5) in SNAME parameters, diagonal added mass and damping."""
    return equations_from_matrices(
        rigid_body_mass(),
        added_mass(),
        damping(quadratic=quadratic_damping),
        assumptions=("quadratic damping",) if quadratic_damping else (),
    )


def _coriolis_text(coriolis: Coriolis) -> str:
    if isinstance(coriolis, str):
        return {"rigid-body": "C_RB only", "none": "no Coriolis terms"}.get(coriolis, coriolis)
    return "C_A entries " + ", ".join(f"[{i}, {j}]" for i, j in coriolis) + " dropped"
