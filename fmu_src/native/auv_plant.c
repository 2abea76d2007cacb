/*
 * AUVPlantC: the 6-DOF AUV plant of auv_model as a native FMI 2.0 co-simulation FMU.
 *
 * A drop-in replacement for the pythonfmu plant AUVPlant: the same variables, parameters,
 * integrator and step semantics (docs/model.md, docs/cosimulation.md).
 *
 * Model (Fossen 2011 notation, SI units, NED frame, zyx Euler angles, 0-based indices):
 *
 *   x   = [eta, nu],  eta = [x, y, z, phi, theta, psi],  nu = [u, v, w, p, q, r]
 *   eta_dot = J(eta) nu,  J = blkdiag(R_b^n(Theta), T_Theta(Theta))                  (Eq. 1-2)
 *   M nu_dot = tau - C(nu) nu - D(nu) nu,  tau = [X, 0, 0, 0, M, N],  g(eta) = 0      (Eq. 3-4)
 *   M       = M_RB + M_A,  M_RB = diag(m, m, m, I_x, I_y, I_z),  M_A = -[added mass derivatives]
 *   C(nu)nu = [nu2 x a; nu1 x a + nu2 x b],  [a; b] = M nu   (skew-symmetric form, Munk moments kept)
 *   D(nu)   = D_L + diag(d_i |nu_i|),  D_L = -[linear damping derivatives],  d_i = -[quadratic ones]
 *
 * 5-DOF reduction: phi and p are read as 0 and their derivatives are 0 (eta0.phi = nu0.p = 0 required).
 *
 * Step semantics of fmi2DoStep(t, h): tau is held constant over the step (zero-order hold) and
 * the state is advanced by n = max(1, ceil(h / max_substep * (1 - 1e-9))) equal classical RK4
 * substeps of h / n. The outputs at t_k are the state at t_k (no direct feedthrough).
 *
 * Errors (fmi2Error, with a message through the FMI logger naming the variable): invalid parameters at
 * fmi2ExitInitializationMode (the rules of VehicleParameters and PlantSettings), non-finite inputs, a
 * non-finite state and the theta = +-90 deg singularity in fmi2DoStep. A failed step leaves the state
 * and the outputs at their last valid values.
 *
 * The floating-point evaluation order follows auv_model (kinematics.eta_dot,
 * AUVModel.hydrodynamic_forces / acceleration / derivative, integrators.rk4_step), so that this
 * FMU and the Python plant agree to round-off.
 *
 * Value references, names and start values come from the generated header
 * auv_plant_variables.h (written by cosim/build/native_plant.py from the Python parameter tables).
 */

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "auv_plant_variables.h"

/* |cos(theta)| below this is the theta = +-90 deg singularity of T_Theta (kinematics.COS_THETA_MIN). */
#define COS_THETA_MIN 1e-6
/* relative slack in the substep count, so that h = n * max_substep gives n substeps (substep_count). */
#define SUBSTEP_SLACK 1e-9
/* relative tolerances of the parameter checks (VehicleParameters.__post_init__). */
#define SYMMETRY_TOLERANCE 1e-9
#define DAMPING_PSD_TOLERANCE 1e-12

#define N_DOF 6
#define N_X 12
/* positions in x = [eta, nu] of the components the 5-DOF reduction removes, and of theta */
#define X_PHI 3
#define X_THETA 4
#define X_P (N_DOF + 3)
#define MESSAGE_LENGTH 1024
#define STATE_MAGIC 0x43565541u /* "AUVC" */
#define STATE_VERSION 1u

/* ------------------------------------------------------------------------------------------ */
/* Instance data                                                                               */
/* ------------------------------------------------------------------------------------------ */

typedef enum {
    MODE_INSTANTIATED,
    MODE_INITIALIZATION,
    MODE_STEP_COMPLETE,
    MODE_TERMINATED,
    MODE_ERROR
} Mode;

/* The model matrices, built once from the parameters at fmi2ExitInitializationMode. */
typedef struct {
    double M[N_DOF][N_DOF];     /* M = M_RB + M_A */
    double M_inv[N_DOF][N_DOF]; /* M^-1 */
    double D_L[N_DOF][N_DOF];   /* linear damping */
    double d_quadratic[N_DOF];  /* D_NL = diag(d_i |nu_i|) */
    int five_dof;
} Model;

/* Everything that makes up the FMU state: copied by fmi2GetFMUstate, serialized as bytes. */
typedef struct {
    Mode mode;
    double time;
    double real[AUV_N_REAL];       /* every Real variable by value reference; outputs hold x */
    int boolean[AUV_N_BOOLEAN];    /* every Boolean variable, by value reference - AUV_VR_BOOLEAN */
    Model model;
} PlantState;

typedef struct {
    fmi2CallbackFunctions callbacks;
    char *instance_name;
    int logging_on;
    int log_events;
    PlantState s;
} Plant;

typedef struct {
    unsigned int magic;
    unsigned int version;
    unsigned long long size;
} StateHeader;

/* ------------------------------------------------------------------------------------------ */
/* Logging                                                                                     */
/* ------------------------------------------------------------------------------------------ */

/* The shortest text that reads back as x: fixed notation for 1e-5 <= |x| < 1e16, else an exponent
 * (like Python's repr, without a trailing ".0"). */
static void format_double(char *buf, size_t size, double x) {
    int digits, exponent, decimals;
    const char *e;
    if (isnan(x)) {
        snprintf(buf, size, "nan");
        return;
    }
    if (isinf(x)) {
        snprintf(buf, size, x > 0 ? "inf" : "-inf");
        return;
    }
    for (digits = 1; digits < 17; digits++) {
        snprintf(buf, size, "%.*e", digits - 1, x);
        if (strtod(buf, NULL) == x) break;
    }
    snprintf(buf, size, "%.*e", digits - 1, x);
    e = strchr(buf, 'e');
    exponent = e != NULL ? (int)strtol(e + 1, NULL, 10) : 0;
    if (exponent >= -5 && exponent < 16) {
        decimals = digits - 1 - exponent;
        snprintf(buf, size, "%.*f", decimals > 0 ? decimals : 0, x);
    }
}

/* Send a message through the FMI logger. The logger treats the message as a printf format, so
 * '%' is doubled. Errors are always reported; other messages only with logging switched on. */
static void log_message(const Plant *plant, fmi2Status status, const char *category, const char *format, ...) {
    char message[MESSAGE_LENGTH];
    char escaped[2 * MESSAGE_LENGTH];
    size_t i, j = 0;
    va_list args;

    if (plant == NULL || plant->callbacks.logger == NULL) return;
    if (status == fmi2OK && !(plant->logging_on && plant->log_events)) return;
    if (status == fmi2Warning && !plant->logging_on) return;

    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    for (i = 0; message[i] != '\0' && j + 2 < sizeof escaped; i++) {
        if (message[i] == '%') escaped[j++] = '%';
        escaped[j++] = message[i];
    }
    escaped[j] = '\0';
    plant->callbacks.logger(plant->callbacks.componentEnvironment, plant->instance_name, status, category,
                            escaped);
}

#define LOG_ERROR(plant, ...) log_message((plant), fmi2Error, "logStatusError", __VA_ARGS__)

/* Log an error, put the instance into the error state and return fmi2Error. */
static fmi2Status fail(Plant *plant, const char *format, ...) {
    char message[MESSAGE_LENGTH];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    LOG_ERROR(plant, "%s", message);
    plant->s.mode = MODE_ERROR;
    return fmi2Error;
}

static const char *mode_name(Mode mode) {
    switch (mode) {
    case MODE_INSTANTIATED: return "instantiated";
    case MODE_INITIALIZATION: return "initialization mode";
    case MODE_STEP_COMPLETE: return "step mode";
    case MODE_TERMINATED: return "terminated";
    default: return "error state";
    }
}

/* Return fmi2Error (with a message, without changing the mode) unless the instance is in a mode of `allowed`. */
#define MODE_BIT(mode) (1u << (mode))
static int check_mode(const Plant *plant, const char *function, unsigned int allowed) {
    if (plant == NULL) return 0;
    if (allowed & MODE_BIT(plant->s.mode)) return 1;
    LOG_ERROR(plant, "%s is not allowed in %s", function, mode_name(plant->s.mode));
    return 0;
}

/* ------------------------------------------------------------------------------------------ */
/* Parameters and derived matrices                                                             */
/* ------------------------------------------------------------------------------------------ */

static const double *vehicle(const PlantState *s) { return &s->real[AUV_VR_VEHICLE]; }

/* M = M_RB + M_A (Eq. 3), with the added-mass couplings off the diagonal. */
static void mass_matrix(const double *p, double M[N_DOF][N_DOF]) {
    const double M_RB[N_DOF] = {p[AUV_P_m], p[AUV_P_m], p[AUV_P_m], p[AUV_P_I_x], p[AUV_P_I_y], p[AUV_P_I_z]};
    const double added[N_DOF] = {p[AUV_P_X_udot], p[AUV_P_Y_vdot], p[AUV_P_Z_wdot],
                                 p[AUV_P_K_pdot], p[AUV_P_M_qdot], p[AUV_P_N_rdot]};
    double M_A[N_DOF][N_DOF] = {{0.0}};
    int i, j;
    for (i = 0; i < N_DOF; i++) M_A[i][i] = -added[i];
    M_A[1][5] = -p[AUV_P_Y_rdot];
    M_A[5][1] = -p[AUV_P_N_vdot];
    M_A[2][4] = -p[AUV_P_Z_qdot];
    M_A[4][2] = -p[AUV_P_M_wdot];
    for (i = 0; i < N_DOF; i++)
        for (j = 0; j < N_DOF; j++) M[i][j] = (i == j ? M_RB[i] : 0.0) + M_A[i][j];
}

/* D_L = -[linear damping derivatives], with the damping couplings off the diagonal. */
static void linear_damping_matrix(const double *p, double D[N_DOF][N_DOF]) {
    const double linear[N_DOF] = {p[AUV_P_X_u], p[AUV_P_Y_v], p[AUV_P_Z_w], p[AUV_P_K_p], p[AUV_P_M_q], p[AUV_P_N_r]};
    int i, j;
    for (i = 0; i < N_DOF; i++)
        for (j = 0; j < N_DOF; j++) D[i][j] = (i == j) ? -linear[i] : 0.0;
    D[1][5] = -p[AUV_P_Y_r];
    D[5][1] = -p[AUV_P_N_v];
    D[2][4] = -p[AUV_P_Z_q];
    D[4][2] = -p[AUV_P_M_w];
}

static const int QUADRATIC_DAMPING[N_DOF] = {AUV_P_X_uu, AUV_P_Y_vv, AUV_P_Z_ww, AUV_P_K_pp, AUV_P_M_qq, AUV_P_N_rr};
static const int POSITIVE_INERTIA[4] = {AUV_P_m, AUV_P_I_x, AUV_P_I_y, AUV_P_I_z};

static double max_abs(double A[N_DOF][N_DOF]) {
    double result = 0.0;
    int i, j;
    for (i = 0; i < N_DOF; i++)
        for (j = 0; j < N_DOF; j++)
            if (fabs(A[i][j]) > result) result = fabs(A[i][j]);
    return result;
}

/* Cholesky factorisation test: 1 if the symmetric matrix A is positive definite. */
static int is_positive_definite(double A[N_DOF][N_DOF]) {
    double L[N_DOF][N_DOF] = {{0.0}};
    int i, j, k;
    for (j = 0; j < N_DOF; j++) {
        double pivot = A[j][j];
        for (k = 0; k < j; k++) pivot -= L[j][k] * L[j][k];
        if (!(pivot > 0.0)) return 0;
        L[j][j] = sqrt(pivot);
        for (i = j + 1; i < N_DOF; i++) {
            double sum = A[i][j];
            for (k = 0; k < j; k++) sum -= L[i][k] * L[j][k];
            L[i][j] = sum / L[j][j];
        }
    }
    return 1;
}

/* The smallest eigenvalue of the symmetric part of A (cyclic Jacobi rotations), for messages and the damping check. */
static double smallest_eigenvalue(double A[N_DOF][N_DOF]) {
    double S[N_DOF][N_DOF];
    double result;
    int i, j, k, sweep;
    for (i = 0; i < N_DOF; i++)
        for (j = 0; j < N_DOF; j++) S[i][j] = 0.5 * (A[i][j] + A[j][i]);
    for (sweep = 0; sweep < 100; sweep++) {
        double off = 0.0;
        for (i = 0; i < N_DOF; i++)
            for (j = i + 1; j < N_DOF; j++) off += S[i][j] * S[i][j];
        if (off < 1e-300) break;
        for (i = 0; i < N_DOF; i++) {
            for (j = i + 1; j < N_DOF; j++) {
                double theta, t, c, sn;
                if (S[i][j] == 0.0) continue;
                theta = (S[j][j] - S[i][i]) / (2.0 * S[i][j]);
                t = (theta >= 0.0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                c = 1.0 / sqrt(t * t + 1.0);
                sn = t * c;
                for (k = 0; k < N_DOF; k++) { /* S <- S G (columns i, j) */
                    double ski = S[k][i], skj = S[k][j];
                    S[k][i] = c * ski - sn * skj;
                    S[k][j] = sn * ski + c * skj;
                }
                for (k = 0; k < N_DOF; k++) { /* S <- G^T S (rows i, j) */
                    double sik = S[i][k], sjk = S[j][k];
                    S[i][k] = c * sik - sn * sjk;
                    S[j][k] = sn * sik + c * sjk;
                }
            }
        }
    }
    result = S[0][0];
    for (i = 1; i < N_DOF; i++)
        if (S[i][i] < result) result = S[i][i];
    return result;
}

/* A^-1 by LU factorisation with partial pivoting, solving A X = I column by column (as numpy.linalg.inv).
 * Returns 0 if A is singular. */
static int invert(double A[N_DOF][N_DOF], double A_inv[N_DOF][N_DOF]) {
    double LU[N_DOF][N_DOF];
    int perm[N_DOF];
    int i, j, k;
    memcpy(LU, A, sizeof LU);
    for (i = 0; i < N_DOF; i++) perm[i] = i;
    for (k = 0; k < N_DOF; k++) {
        int pivot_row = k;
        for (i = k + 1; i < N_DOF; i++)
            if (fabs(LU[i][k]) > fabs(LU[pivot_row][k])) pivot_row = i;
        if (LU[pivot_row][k] == 0.0) return 0;
        if (pivot_row != k) {
            double row[N_DOF];
            int p = perm[k];
            memcpy(row, LU[k], sizeof row);
            memcpy(LU[k], LU[pivot_row], sizeof row);
            memcpy(LU[pivot_row], row, sizeof row);
            perm[k] = perm[pivot_row];
            perm[pivot_row] = p;
        }
        for (i = k + 1; i < N_DOF; i++) {
            LU[i][k] /= LU[k][k];
            for (j = k + 1; j < N_DOF; j++) LU[i][j] -= LU[i][k] * LU[k][j];
        }
    }
    for (j = 0; j < N_DOF; j++) {
        double y[N_DOF];
        for (i = 0; i < N_DOF; i++) { /* L y = P e_j */
            double sum = (perm[i] == j) ? 1.0 : 0.0;
            for (k = 0; k < i; k++) sum -= LU[i][k] * y[k];
            y[i] = sum;
        }
        for (i = N_DOF - 1; i >= 0; i--) { /* U x = y */
            double sum = y[i];
            for (k = i + 1; k < N_DOF; k++) sum -= LU[i][k] * A_inv[k][j];
            A_inv[i][j] = sum / LU[i][i];
        }
    }
    return 1;
}

/* Check every parameter (VehicleParameters.__post_init__ and PlantSettings); log each problem. Returns the count. */
static int validate_parameters(const Plant *plant) {
    const PlantState *s = &plant->s;
    const double *p = vehicle(s);
    char a[40], b[40], c[40], d[40];
    int problems = 0, finite = 1, i;
    double M[N_DOF][N_DOF], D[N_DOF][N_DOF];

    for (i = 0; i < AUV_N_VEHICLE; i++) {
        if (!isfinite(p[i])) {
            format_double(a, sizeof a, p[i]);
            LOG_ERROR(plant, "vehicle parameter %s must be a finite number, got %s", AUV_REAL_NAMES[AUV_VR_VEHICLE + i], a);
            problems++;
            finite = 0;
        }
    }
    for (i = 0; i < AUV_N_STATE; i++) {
        double x0 = s->real[AUV_VR_STATE0 + i];
        if (!isfinite(x0)) {
            format_double(a, sizeof a, x0);
            LOG_ERROR(plant, "initial state %s must be a finite number, got %s", AUV_REAL_NAMES[AUV_VR_STATE0 + i], a);
            problems++;
        }
    }
    if (!(isfinite(s->real[AUV_VR_MAX_SUBSTEP]) && s->real[AUV_VR_MAX_SUBSTEP] > 0.0)) {
        format_double(a, sizeof a, s->real[AUV_VR_MAX_SUBSTEP]);
        LOG_ERROR(plant, "plant setting max_substep must be a finite number > 0 s, got %s", a);
        problems++;
    }
    if (s->boolean[AUV_VR_FIVE_DOF - AUV_VR_BOOLEAN] &&
        (s->real[AUV_VR_STATE0 + X_PHI] != 0.0 || s->real[AUV_VR_STATE0 + X_P] != 0.0)) {
        format_double(a, sizeof a, s->real[AUV_VR_STATE0 + X_PHI]);
        format_double(b, sizeof b, s->real[AUV_VR_STATE0 + X_P]);
        LOG_ERROR(plant, "with five_dof = true, %s and %s must be 0 (got %s and %s)",
                  AUV_REAL_NAMES[AUV_VR_STATE0 + X_PHI], AUV_REAL_NAMES[AUV_VR_STATE0 + X_P], a, b);
        problems++;
    }
    for (i = 0; i < 4; i++) {
        int k = POSITIVE_INERTIA[i];
        if (isfinite(p[k]) && p[k] <= 0.0) {
            format_double(a, sizeof a, p[k]);
            LOG_ERROR(plant, "vehicle parameter %s must be > 0, got %s", AUV_REAL_NAMES[AUV_VR_VEHICLE + k], a);
            problems++;
        }
    }
    for (i = 0; i < N_DOF; i++) {
        int k = QUADRATIC_DAMPING[i];
        if (isfinite(p[k]) && p[k] > 0.0) {
            format_double(a, sizeof a, p[k]);
            LOG_ERROR(plant,
                      "vehicle parameter %s must be <= 0 (a positive quadratic damping derivative generates energy), "
                      "got %s",
                      AUV_REAL_NAMES[AUV_VR_VEHICLE + k], a);
            problems++;
        }
    }
    if (!finite) return problems; /* the matrix checks need finite entries */

    mass_matrix(p, M);
    {
        double tolerance = SYMMETRY_TOLERANCE * fmax(1.0, max_abs(M));
        int symmetric = 1, row, col;
        for (row = 0; row < N_DOF; row++)
            for (col = 0; col < N_DOF; col++)
                if (fabs(M[row][col] - M[col][row]) > tolerance) symmetric = 0;
        if (!symmetric) {
            format_double(a, sizeof a, p[AUV_P_Y_rdot]);
            format_double(b, sizeof b, p[AUV_P_N_vdot]);
            format_double(c, sizeof c, p[AUV_P_Z_qdot]);
            format_double(d, sizeof d, p[AUV_P_M_wdot]);
            LOG_ERROR(plant,
                      "the mass matrix must be symmetric: added mass couplings must satisfy Y_rdot == N_vdot and "
                      "Z_qdot == M_wdot, got Y_rdot=%s, N_vdot=%s, Z_qdot=%s, M_wdot=%s",
                      a, b, c, d);
            problems++;
        } else if (!is_positive_definite(M)) {
            snprintf(a, sizeof a, "%.6g", smallest_eigenvalue(M));
            LOG_ERROR(plant,
                      "the mass matrix M = M_RB + M_A must be positive definite (its Cholesky factorisation fails); "
                      "its smallest eigenvalue is %s (check m, I_x, I_y, I_z and the added mass derivatives "
                      "X_udot ... N_rdot)",
                      a);
            problems++;
        }
    }
    linear_damping_matrix(p, D);
    {
        double lambda_min = smallest_eigenvalue(D);
        if (lambda_min < -DAMPING_PSD_TOLERANCE * fmax(1.0, max_abs(D))) {
            snprintf(a, sizeof a, "%.6g", lambda_min);
            LOG_ERROR(plant,
                      "the linear damping matrix must be positive semidefinite (damping that generates energy); the "
                      "smallest eigenvalue of its symmetric part is %s (check X_u ... N_r and the couplings Y_r, "
                      "N_v, Z_q, M_w)",
                      a);
            problems++;
        }
    }
    return problems;
}

/* Build the model matrices (AUVModel.__init__). Returns 0 if M cannot be inverted. */
static int build_model(PlantState *s) {
    const double *p = vehicle(s);
    Model *model = &s->model;
    int i;
    mass_matrix(p, model->M);
    linear_damping_matrix(p, model->D_L);
    for (i = 0; i < N_DOF; i++) model->d_quadratic[i] = -p[QUADRATIC_DAMPING[i]];
    model->five_dof = s->boolean[AUV_VR_FIVE_DOF - AUV_VR_BOOLEAN] != 0;
    return invert(model->M, model->M_inv);
}

/* ------------------------------------------------------------------------------------------ */
/* The equations of motion                                                                     */
/* ------------------------------------------------------------------------------------------ */

typedef enum { DERIVATIVE_OK, DERIVATIVE_SINGULAR } DerivativeResult;

/* eta_dot = J(eta) nu without building J (kinematics.eta_dot): R_b^n [u v w] and T_Theta [p q r]. */
static DerivativeResult kinematics(const double eta[N_DOF], const double nu[N_DOF], double eta_dot[N_DOF]) {
    const double phi = eta[3], theta = eta[4], psi = eta[5];
    const double u = nu[0], v = nu[1], w = nu[2], p = nu[3], q = nu[4], r = nu[5];
    const double cth = cos(theta);
    double cphi, sphi, sth, cpsi, spsi, v1, w1, u2, w2, qr;
    if (fabs(cth) < COS_THETA_MIN) return DERIVATIVE_SINGULAR;
    cphi = cos(phi);
    sphi = sin(phi);
    sth = sin(theta);
    cpsi = cos(psi);
    spsi = sin(psi);
    /* R [u, v, w]: the body velocity rotated by R_x(phi), then R_y(theta), then R_z(psi) */
    v1 = cphi * v - sphi * w;
    w1 = sphi * v + cphi * w;
    u2 = cth * u + sth * w1;
    w2 = -sth * u + cth * w1;
    qr = sphi * q + cphi * r;
    eta_dot[0] = cpsi * u2 - spsi * v1;
    eta_dot[1] = spsi * u2 + cpsi * v1;
    eta_dot[2] = w2;
    /* T_Theta [p, q, r] */
    eta_dot[3] = p + qr * sth / cth;
    eta_dot[4] = cphi * q - sphi * r;
    eta_dot[5] = qr / cth;
    return DERIVATIVE_OK;
}

static double dot(const double row[N_DOF], const double x[N_DOF]) {
    double sum = 0.0;
    int j;
    for (j = 0; j < N_DOF; j++) sum += row[j] * x[j];
    return sum;
}

/* f(nu) = -C(nu) nu - D(nu) nu (AUVModel.hydrodynamic_forces). */
static void hydrodynamic_forces(const Model *model, const double nu[N_DOF], double f[N_DOF]) {
    const double u = nu[0], v = nu[1], w = nu[2], p = nu[3], q = nu[4], r = nu[5];
    double Mnu[N_DOF], Cnu[N_DOF];
    double a0, a1, a2, b0, b1, b2;
    int i;
    /* [a; b] = M nu */
    for (i = 0; i < N_DOF; i++) Mnu[i] = dot(model->M[i], nu);
    a0 = Mnu[0], a1 = Mnu[1], a2 = Mnu[2], b0 = Mnu[3], b1 = Mnu[4], b2 = Mnu[5];
    /* C(nu) nu = [nu2 x a; nu1 x a + nu2 x b] (Fossen 2011, Thm 3.2) */
    Cnu[0] = q * a2 - r * a1;
    Cnu[1] = r * a0 - p * a2;
    Cnu[2] = p * a1 - q * a0;
    Cnu[3] = v * a2 - w * a1 + q * b2 - r * b1;
    Cnu[4] = w * a0 - u * a2 + r * b0 - p * b2;
    Cnu[5] = u * a1 - v * a0 + p * b1 - q * b0;
    /* D(nu) nu = D_L nu + diag(d_i |nu_i|) nu */
    for (i = 0; i < N_DOF; i++) f[i] = -Cnu[i] - dot(model->D_L[i], nu) - model->d_quadratic[i] * fabs(nu[i]) * nu[i];
}

/* x_dot of the 12-state x = [eta, nu] under tau_a = (X, M, N) (AUVModel.derivative). */
static DerivativeResult derivative(const Model *model, const double x[N_X], const double tau_a[3], double x_dot[N_X]) {
    double eta[N_DOF], nu[N_DOF], f[N_DOF];
    int i;
    memcpy(eta, x, sizeof eta);
    memcpy(nu, x + N_DOF, sizeof nu);
    if (model->five_dof) { /* phi and p are read as 0 */
        eta[X_PHI] = 0.0;
        nu[X_P - N_DOF] = 0.0;
    }
    if (kinematics(eta, nu, x_dot) != DERIVATIVE_OK) return DERIVATIVE_SINGULAR;
    if (model->five_dof) x_dot[X_PHI] = 0.0;
    /* nu_dot = M^-1 (tau + f(nu)), tau = [X, 0, 0, 0, M, N] */
    hydrodynamic_forces(model, nu, f);
    f[0] += tau_a[0];
    f[4] += tau_a[1];
    f[5] += tau_a[2];
    for (i = 0; i < N_DOF; i++) x_dot[N_DOF + i] = dot(model->M_inv[i], f);
    if (model->five_dof) x_dot[X_P] = 0.0;
    return DERIVATIVE_OK;
}

/* One classical RK4 step of size h (integrators.rk4_step); x is overwritten with the new state.
 * On a singularity, *theta_singular is the pitch angle of the offending stage. */
static DerivativeResult rk4_step(const Model *model, double x[N_X], const double tau_a[3], double h,
                                 double *theta_singular) {
    double k1[N_X], k2[N_X], k3[N_X], k4[N_X], stage[N_X];
    double *k[4] = {k1, k2, k3, k4};
    const double stage_factor[4] = {0.0, 0.5 * h, 0.5 * h, h};
    int i, j;
    memcpy(stage, x, sizeof stage);
    for (j = 0; j < 4; j++) {
        if (j > 0)
            for (i = 0; i < N_X; i++) stage[i] = x[i] + stage_factor[j] * k[j - 1][i];
        if (derivative(model, stage, tau_a, k[j]) != DERIVATIVE_OK) {
            *theta_singular = stage[X_THETA];
            return DERIVATIVE_SINGULAR;
        }
    }
    for (i = 0; i < N_X; i++) x[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    return DERIVATIVE_OK;
}

/* n = max(1, ceil(h / max_substep * (1 - 1e-9))) (integrators.substep_count); 0 if too large to count. */
static long substep_count(double h, double max_substep) {
    double n = ceil(h / max_substep * (1.0 - SUBSTEP_SLACK));
    if (!(n < 2147483647.0)) return 0;
    return n < 1.0 ? 1 : (long)n;
}

/* ------------------------------------------------------------------------------------------ */
/* FMI 2.0: common functions                                                                   */
/* ------------------------------------------------------------------------------------------ */

static void set_defaults(PlantState *s) {
    memset(s, 0, sizeof *s);
    s->mode = MODE_INSTANTIATED;
    memcpy(s->real, AUV_REAL_START, sizeof s->real);
    memcpy(s->boolean, AUV_BOOLEAN_START, sizeof s->boolean);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Plant *plant = (Plant *)c;
    size_t i;
    if (plant == NULL) return fmi2Error;
    plant->logging_on = loggingOn ? 1 : 0;
    plant->log_events = 1;
    if (nCategories > 0) plant->log_events = 0;
    for (i = 0; i < nCategories; i++) {
        const char *category = categories[i];
        if (category == NULL) continue;
        if (strcmp(category, "logEvents") == 0 || strcmp(category, "logAll") == 0) {
            plant->log_events = 1;
        } else if (strcmp(category, "logStatusError") != 0 && strcmp(category, "logStatusWarning") != 0) {
            LOG_ERROR(plant, "unknown log category \"%s\"; valid categories: logEvents, logStatusWarning, "
                             "logStatusError, logAll", category);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Plant *plant;
    const char *name = instanceName != NULL ? instanceName : "";
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        if (functions != NULL && functions->logger != NULL)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              "fmi2Instantiate: the allocateMemory and freeMemory callbacks are required");
        return NULL;
    }
    if (instanceName == NULL || instanceName[0] == '\0') {
        if (functions->logger != NULL)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              "fmi2Instantiate: the instance name must not be empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger != NULL)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              "fmi2Instantiate: " AUV_MODEL_IDENTIFIER " supports co-simulation only");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, AUV_GUID) != 0) {
        if (functions->logger != NULL)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              "fmi2Instantiate: wrong GUID (the modelDescription.xml does not belong to this binary)");
        return NULL;
    }
    plant = (Plant *)functions->allocateMemory(1, sizeof(Plant));
    if (plant == NULL) return NULL;
    memset(plant, 0, sizeof *plant);
    plant->callbacks = *functions;
    plant->instance_name = (char *)functions->allocateMemory(strlen(instanceName) + 1, 1);
    if (plant->instance_name == NULL) {
        functions->freeMemory(plant);
        return NULL;
    }
    strcpy(plant->instance_name, instanceName);
    plant->logging_on = loggingOn ? 1 : 0;
    plant->log_events = 1;
    set_defaults(&plant->s);
    log_message(plant, fmi2OK, "logEvents", "fmi2Instantiate: %s", instanceName);
    return plant;
}

void fmi2FreeInstance(fmi2Component c) {
    Plant *plant = (Plant *)c;
    fmi2CallbackFreeMemory free_memory;
    if (plant == NULL) return;
    free_memory = plant->callbacks.freeMemory;
    free_memory(plant->instance_name);
    free_memory(plant);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Plant *plant = (Plant *)c;
    char a[40];
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!check_mode(plant, "fmi2SetupExperiment", MODE_BIT(MODE_INSTANTIATED))) return fmi2Error;
    if (!isfinite(startTime)) {
        format_double(a, sizeof a, startTime);
        LOG_ERROR(plant, "fmi2SetupExperiment: the start time must be finite, got %s", a);
        return fmi2Error;
    }
    plant->s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Plant *plant = (Plant *)c;
    if (!check_mode(plant, "fmi2EnterInitializationMode", MODE_BIT(MODE_INSTANTIATED))) return fmi2Error;
    plant->s.mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Plant *plant = (Plant *)c;
    PlantState *s;
    int problems;
    if (!check_mode(plant, "fmi2ExitInitializationMode", MODE_BIT(MODE_INITIALIZATION))) return fmi2Error;
    s = &plant->s;
    problems = validate_parameters(plant);
    if (problems > 0) {
        return fail(plant, "fmi2ExitInitializationMode: %d invalid parameter%s (see the messages above)", problems,
                    problems == 1 ? "" : "s");
    }
    if (!build_model(s)) return fail(plant, "fmi2ExitInitializationMode: the mass matrix M is singular");
    /* x(t0) = [eta0, nu0] */
    memcpy(&s->real[AUV_VR_STATE], &s->real[AUV_VR_STATE0], AUV_N_STATE * sizeof(double));
    s->mode = MODE_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Plant *plant = (Plant *)c;
    if (plant == NULL) return fmi2Error;
    plant->s.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Plant *plant = (Plant *)c;
    if (plant == NULL) return fmi2Error;
    set_defaults(&plant->s);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------ */
/* FMI 2.0: getting and setting variables                                                      */
/* ------------------------------------------------------------------------------------------ */

static int is_pre_initialization(const Plant *plant) {
    return plant->s.mode == MODE_INSTANTIATED || plant->s.mode == MODE_INITIALIZATION;
}

static int in_block(fmi2ValueReference r, unsigned int first, unsigned int count) {
    return r >= first && r - first < count;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Plant *plant = (Plant *)c;
    size_t i;
    if (plant == NULL) return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= AUV_N_REAL) {
            LOG_ERROR(plant, "fmi2GetReal: unknown value reference %u", r);
            return fmi2Error;
        }
        /* before initialization the outputs show the initial state [eta0, nu0] */
        if (in_block(r, AUV_VR_STATE, AUV_N_STATE) && is_pre_initialization(plant))
            value[i] = plant->s.real[AUV_VR_STATE0 + (r - AUV_VR_STATE)];
        else
            value[i] = plant->s.real[r];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Plant *plant = (Plant *)c;
    size_t i;
    if (!check_mode(plant, "fmi2SetReal",
                    MODE_BIT(MODE_INSTANTIATED) | MODE_BIT(MODE_INITIALIZATION) | MODE_BIT(MODE_STEP_COMPLETE)))
        return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= AUV_N_REAL) {
            LOG_ERROR(plant, "fmi2SetReal: unknown value reference %u", r);
            return fmi2Error;
        }
        if (r < AUV_VR_TAU) {
            LOG_ERROR(plant, "fmi2SetReal: %s is an output and cannot be set", AUV_REAL_NAMES[r]);
            return fmi2Error;
        }
        if (r >= AUV_VR_PARAMETER && !is_pre_initialization(plant)) {
            LOG_ERROR(plant, "fmi2SetReal: parameter %s has variability \"fixed\" and cannot be changed after "
                             "initialization", AUV_REAL_NAMES[r]);
            return fmi2Error;
        }
        plant->s.real[r] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Plant *plant = (Plant *)c;
    size_t i;
    if (plant == NULL) return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (!in_block(vr[i], AUV_VR_BOOLEAN, AUV_N_BOOLEAN)) {
            LOG_ERROR(plant, "fmi2GetBoolean: unknown value reference %u", vr[i]);
            return fmi2Error;
        }
        value[i] = plant->s.boolean[vr[i] - AUV_VR_BOOLEAN] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Plant *plant = (Plant *)c;
    size_t i;
    if (!check_mode(plant, "fmi2SetBoolean", MODE_BIT(MODE_INSTANTIATED) | MODE_BIT(MODE_INITIALIZATION) |
                                                 MODE_BIT(MODE_STEP_COMPLETE)))
        return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (!in_block(vr[i], AUV_VR_BOOLEAN, AUV_N_BOOLEAN)) {
            LOG_ERROR(plant, "fmi2SetBoolean: unknown value reference %u", vr[i]);
            return fmi2Error;
        }
        if (!is_pre_initialization(plant)) {
            LOG_ERROR(plant, "fmi2SetBoolean: parameter %s has variability \"fixed\" and cannot be changed after "
                             "initialization", AUV_BOOLEAN_NAMES[vr[i] - AUV_VR_BOOLEAN]);
            return fmi2Error;
        }
        plant->s.boolean[vr[i] - AUV_VR_BOOLEAN] = value[i] ? 1 : 0;
    }
    return fmi2OK;
}

/* There are no Integer or String variables. */
static fmi2Status no_variables(Plant *plant, const char *function, size_t nvr, const fmi2ValueReference vr[]) {
    if (plant == NULL) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR(plant, "%s: unknown value reference %u (this FMU has no variables of that type)", function,
              vr != NULL ? vr[0] : 0u);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)value;
    return no_variables((Plant *)c, "fmi2GetInteger", nvr, vr);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)value;
    return no_variables((Plant *)c, "fmi2SetInteger", nvr, vr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)value;
    return no_variables((Plant *)c, "fmi2GetString", nvr, vr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)value;
    return no_variables((Plant *)c, "fmi2SetString", nvr, vr);
}

/* ------------------------------------------------------------------------------------------ */
/* FMI 2.0: FMU state                                                                          */
/* ------------------------------------------------------------------------------------------ */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Plant *plant = (Plant *)c;
    PlantState *copy;
    if (plant == NULL || FMUstate == NULL) return fmi2Error;
    copy = (PlantState *)*FMUstate;
    if (copy == NULL) {
        copy = (PlantState *)plant->callbacks.allocateMemory(1, sizeof(PlantState));
        if (copy == NULL) {
            LOG_ERROR(plant, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    }
    *copy = plant->s;
    *FMUstate = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Plant *plant = (Plant *)c;
    if (plant == NULL) return fmi2Error;
    if (FMUstate == NULL) {
        LOG_ERROR(plant, "fmi2SetFMUstate: the FMU state is NULL");
        return fmi2Error;
    }
    plant->s = *(const PlantState *)FMUstate;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Plant *plant = (Plant *)c;
    if (plant == NULL || FMUstate == NULL) return fmi2Error;
    if (*FMUstate != NULL) plant->callbacks.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Plant *plant = (Plant *)c;
    (void)FMUstate;
    if (plant == NULL || size == NULL) return fmi2Error;
    *size = sizeof(StateHeader) + sizeof(PlantState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    Plant *plant = (Plant *)c;
    StateHeader header;
    if (plant == NULL) return fmi2Error;
    if (FMUstate == NULL || serializedState == NULL || size < sizeof header + sizeof(PlantState)) {
        LOG_ERROR(plant, "fmi2SerializeFMUstate: needs a state and a buffer of %lu bytes, got %lu bytes",
                  (unsigned long)(sizeof header + sizeof(PlantState)), (unsigned long)size);
        return fmi2Error;
    }
    header.magic = STATE_MAGIC;
    header.version = STATE_VERSION;
    header.size = sizeof(PlantState);
    memcpy(serializedState, &header, sizeof header);
    memcpy(serializedState + sizeof header, FMUstate, sizeof(PlantState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Plant *plant = (Plant *)c;
    StateHeader header;
    PlantState *copy;
    if (plant == NULL || FMUstate == NULL) return fmi2Error;
    if (serializedState == NULL || size != sizeof header + sizeof(PlantState)) {
        LOG_ERROR(plant, "fmi2DeSerializeFMUstate: expected %lu bytes, got %lu",
                  (unsigned long)(sizeof header + sizeof(PlantState)), (unsigned long)size);
        return fmi2Error;
    }
    memcpy(&header, serializedState, sizeof header);
    if (header.magic != STATE_MAGIC || header.version != STATE_VERSION || header.size != sizeof(PlantState)) {
        LOG_ERROR(plant, "fmi2DeSerializeFMUstate: the bytes are not a serialized " AUV_MODEL_IDENTIFIER
                         " state of this build");
        return fmi2Error;
    }
    copy = (PlantState *)*FMUstate;
    if (copy == NULL) {
        copy = (PlantState *)plant->callbacks.allocateMemory(1, sizeof(PlantState));
        if (copy == NULL) {
            LOG_ERROR(plant, "fmi2DeSerializeFMUstate: out of memory");
            return fmi2Error;
        }
    }
    memcpy(copy, serializedState + sizeof header, sizeof(PlantState));
    *FMUstate = copy;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    LOG_ERROR((Plant *)c, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative=\"false\")");
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------------ */
/* FMI 2.0: co-simulation                                                                      */
/* ------------------------------------------------------------------------------------------ */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR((Plant *)c, "fmi2SetRealInputDerivatives: the inputs are held constant over a step "
                          "(canInterpolateInputs=\"false\")");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR((Plant *)c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=\"0\")");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Plant *plant = (Plant *)c;
    PlantState *s;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    double x[N_X], tau_a[3], dt, max_substep;
    char a[40], b[40], d[40];
    long n, i;
    int j;
    (void)noSetFMUStatePriorToCurrentPoint;

    if (!check_mode(plant, "fmi2DoStep", MODE_BIT(MODE_STEP_COMPLETE))) return fmi2Error;
    s = &plant->s;
    format_double(a, sizeof a, t);
    format_double(b, sizeof b, h);
    if (!(h > 0.0 && isfinite(h)))
        return fail(plant, "fmi2DoStep at t = %s s: the communication step size must be a finite number > 0, got %s",
                    a, b);
    /* zero-order hold of tau = [X, 0, 0, 0, M, N] over the step */
    for (j = 0; j < AUV_N_TAU; j++) {
        tau_a[j] = s->real[AUV_VR_TAU + j];
        if (!isfinite(tau_a[j])) {
            format_double(d, sizeof d, tau_a[j]);
            return fail(plant, "input %s is not finite at t = %s s: got %s", AUV_REAL_NAMES[AUV_VR_TAU + j], a, d);
        }
    }
    max_substep = s->real[AUV_VR_MAX_SUBSTEP];
    n = substep_count(h, max_substep);
    if (n == 0)
        return fail(plant, "fmi2DoStep at t = %s s: step size h = %s s needs too many substeps of max_substep", a, b);
    dt = h / (double)n;

    memcpy(x, &s->real[AUV_VR_STATE], sizeof x);
    for (i = 0; i < n; i++) {
        double theta = 0.0;
        if (rk4_step(&s->model, x, tau_a, dt, &theta) != DERIVATIVE_OK) {
            format_double(d, sizeof d, theta * (180.0 / 3.14159265358979323846));
            format_double(b, sizeof b, t + (double)i * dt);
            return fail(plant,
                        "pitch angle theta = %s deg at t = %s s is at the +-90 deg singularity of the zyx Euler-angle "
                        "kinematics (T_Theta is undefined there)",
                        d, b);
        }
    }
    for (j = 0; j < N_X; j++) {
        if (!isfinite(x[j]))
            return fail(plant, "integration from t = %s s over %s s gave a non-finite state (%s is %s)", a, b,
                        AUV_REAL_NAMES[AUV_VR_STATE + j], isnan(x[j]) ? "nan" : "inf");
    }
    memcpy(&s->real[AUV_VR_STATE], x, sizeof x);
    s->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    LOG_ERROR((Plant *)c, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending, so there is nothing to cancel");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Plant *plant = (Plant *)c;
    if (plant == NULL || value == NULL) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = plant->s.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Plant *plant = (Plant *)c;
    if (plant == NULL || value == NULL) return fmi2Error;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}
