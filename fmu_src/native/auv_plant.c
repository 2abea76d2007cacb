/*
 * auv_plant.c: the mathematics of the native plant AUVPlantC, apart from any FMI (the FMI side
 * is plant_fmu.c): the 6-DOF AUV plant of auv_model.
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
 * In an irrotational ocean current of NED velocity v_c and acceleration a_c (Fossen 2011, r_g = 0):
 *
 *   v_c^b = R^T v_c,  a_c^b = R^T a_c,  nu_r = nu - [v_c^b; 0],  eta_dot = J(eta) nu   (over ground)
 *   nu_r_dot = M^-1 (f(nu_r) - [m a_c^b; 0] + tau),  nu_dot = nu_r_dot + [a_c^b - omega x v_c^b; 0]
 *
 * and with all six current components exactly 0 the still-water equations above.
 *
 * M, M^-1 and D_L are block-diagonal under the DOF permutation (u), (p), (v, r), (w, q): the
 * couplings are the only off-diagonal entries a parameter set can hold. As in auv_model's hot
 * path, the products are spelled out on those blocks and M^-1 is the closed-form inverse of each
 * block: the same operations in the same order as auv_model (kinematics.eta_dot,
 * AUVModel.hydrodynamic_forces / acceleration / derivative_list, integrators.rk4_step), so that
 * the native plant and the Python plant agree to the last bit (compiled with -ffp-contract=off).
 *
 * 5-DOF reduction: phi and p are read as 0 and their derivatives are 0.
 *
 * The parameter checks apply the rule tables of auv_model.parameters, rule by rule, from the
 * header generated from them (auv_plant_rules.h), with the same method: the closed-form smallest
 * eigenvalue of each block.
 */

#include "auv_plant.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "auv_plant_rules.h"
#include "fmu_core.h" /* fmu_format_double */
#include "auv_plant_variables.h"

/* |cos(theta)| below this is the theta = +-90 deg singularity of T_Theta (kinematics.COS_THETA_MIN). */
#define COS_THETA_MIN 1e-6
/* relative slack in the substep count, so that h = n * max_substep gives n substeps (substep_count). */
#define SUBSTEP_SLACK 1e-9

/* positions of the block entries (row, column) in the order of auv_model.parameters.BLOCK_ENTRIES */
enum { E00, E11, E15, E22, E24, E33, E42, E44, E51, E55, N_ENTRIES };
/* the coupled 2 x 2 blocks (PAIRS): their entries (i, i), (i, j), (j, i), (j, j) */
static const int PAIR_ENTRIES[2][4] = {{E11, E15, E51, E55}, {E22, E24, E42, E44}};

/* -[derivatives] on the block entries: the diagonal ones, and (1, 5), (5, 1), (2, 4), (4, 2)
 * (auv_model.parameters._entries) */
static void entries(const double diagonal[N_DOF], double c15, double c51, double c24, double c42, double out[]) {
    out[E00] = -diagonal[0], out[E11] = -diagonal[1], out[E15] = -c15, out[E22] = -diagonal[2];
    out[E24] = -c24, out[E33] = -diagonal[3], out[E42] = -c42, out[E44] = -diagonal[4];
    out[E51] = -c51, out[E55] = -diagonal[5];
}

/* M = M_RB + M_A on the block entries (VehicleParameters.mass_entries) */
static void mass_entries(const double *p, double M[]) {
    const double rigid[N_DOF] = {p[AUV_P_m], p[AUV_P_m], p[AUV_P_m], p[AUV_P_I_x], p[AUV_P_I_y], p[AUV_P_I_z]};
    const double added[N_DOF] = {p[AUV_P_X_udot], p[AUV_P_Y_vdot], p[AUV_P_Z_wdot],
                                 p[AUV_P_K_pdot], p[AUV_P_M_qdot], p[AUV_P_N_rdot]};
    static const int DIAGONAL[N_DOF] = {E00, E11, E22, E33, E44, E55};
    double A[N_ENTRIES];
    entries(added, p[AUV_P_Y_rdot], p[AUV_P_N_vdot], p[AUV_P_Z_qdot], p[AUV_P_M_wdot], A);
    for (int k = 0; k < N_ENTRIES; k++) M[k] = 0.0 + A[k];
    for (int i = 0; i < N_DOF; i++) M[DIAGONAL[i]] = rigid[i] + A[DIAGONAL[i]];
}

/* D_L on the block entries (VehicleParameters.linear_damping_entries) */
static void linear_damping_entries(const double *p, double D[]) {
    const double linear[N_DOF] = {p[AUV_P_X_u], p[AUV_P_Y_v], p[AUV_P_Z_w], p[AUV_P_K_p], p[AUV_P_M_q], p[AUV_P_N_r]};
    entries(linear, p[AUV_P_Y_r], p[AUV_P_N_v], p[AUV_P_Z_q], p[AUV_P_M_w], D);
}

/* the inverse of the block-diagonal matrix (kinetics.invert_blocks); 0 if it is singular */
static int invert_blocks(const double A[], double A_inv[]) {
    if (A[E00] == 0.0 || A[E33] == 0.0) return 0;
    A_inv[E00] = 1.0 / A[E00];
    A_inv[E33] = 1.0 / A[E33];
    for (int k = 0; k < 2; k++) {
        const int ii = PAIR_ENTRIES[k][0], ij = PAIR_ENTRIES[k][1], ji = PAIR_ENTRIES[k][2], jj = PAIR_ENTRIES[k][3];
        const double a = A[ii], b = A[ij], c = A[ji], d = A[jj];
        if (b == 0.0 && c == 0.0) {
            if (a == 0.0 || d == 0.0) return 0;
            A_inv[ii] = 1.0 / a, A_inv[ij] = 0.0, A_inv[ji] = 0.0, A_inv[jj] = 1.0 / d;
        } else {
            const double det = a * d - b * c;
            if (det == 0.0) return 0;
            A_inv[ii] = d / det, A_inv[ij] = -b / det, A_inv[ji] = -c / det, A_inv[jj] = a / det;
        }
    }
    return 1;
}

/* the smallest eigenvalue of the symmetric part of a block-diagonal matrix, from the closed form
 * of each block (auv_model.parameters.smallest_eigenvalue) */
static double smallest_eigenvalue(const double A[]) {
    double lowest = A[E00] <= A[E33] ? A[E00] : A[E33];
    for (int k = 0; k < 2; k++) {
        const double a = A[PAIR_ENTRIES[k][0]], d = A[PAIR_ENTRIES[k][3]];
        const double b = 0.5 * (A[PAIR_ENTRIES[k][1]] + A[PAIR_ENTRIES[k][2]]);
        const double mean = 0.5 * (a + d), radius = hypot(0.5 * (a - d), b);
        /* the larger root, then the smaller as det / larger (no cancellation when it is small) */
        const double high = mean + radius;
        const double low = high > 0.0 ? (a * d - b * b) / high : mean - radius;
        if (low < lowest) lowest = low;
    }
    return lowest;
}

int plant_build(PlantModel *model, const double vehicle[], int five_dof) {
    static const int QUADRATIC[N_DOF] = {AUV_P_X_uu, AUV_P_Y_vv, AUV_P_Z_ww, AUV_P_K_pp, AUV_P_M_qq, AUV_P_N_rr};
    mass_entries(vehicle, model->M);
    linear_damping_entries(vehicle, model->D_L);
    for (int i = 0; i < N_DOF; i++) model->d_quadratic[i] = -vehicle[QUADRATIC[i]];
    model->m = vehicle[AUV_P_m];
    model->five_dof = five_dof != 0;
    return invert_blocks(model->M, model->M_inv);
}

/* ------------------------------------------------------------------------------------------ */
/* The equations of motion                                                                     */
/* ------------------------------------------------------------------------------------------ */

/* eta_dot = J(eta) nu without building J (kinematics.eta_dot): R_b^n [u v w] and T_Theta [p q r]. */
static PlantResult kinematics(const double eta[N_DOF], const double nu[N_DOF], double eta_dot[N_DOF]) {
    const double phi = eta[3], theta = eta[4], psi = eta[5];
    const double u = nu[0], v = nu[1], w = nu[2], p = nu[3], q = nu[4], r = nu[5];
    const double cth = cos(theta);
    if (fabs(cth) < COS_THETA_MIN) return PLANT_SINGULAR;
    const double cphi = cos(phi), sphi = sin(phi), sth = sin(theta), cpsi = cos(psi), spsi = sin(psi);
    /* R [u, v, w]: the body velocity rotated by R_x(phi), then R_y(theta), then R_z(psi) */
    const double v1 = cphi * v - sphi * w;
    const double w1 = sphi * v + cphi * w;
    const double u2 = cth * u + sth * w1;
    const double w2 = -sth * u + cth * w1;
    const double qr = sphi * q + cphi * r;
    eta_dot[0] = cpsi * u2 - spsi * v1;
    eta_dot[1] = spsi * u2 + cpsi * v1;
    eta_dot[2] = w2;
    /* T_Theta [p, q, r] */
    eta_dot[3] = p + qr * sth / cth;
    eta_dot[4] = cphi * q - sphi * r;
    eta_dot[5] = qr / cth;
    return PLANT_OK;
}

/* f(nu) = -C(nu) nu - D(nu) nu (AUVModel.hydrodynamic_forces) */
static void hydrodynamic_forces(const PlantModel *model, const double nu[N_DOF], double f[N_DOF]) {
    const double u = nu[0], v = nu[1], w = nu[2], q = nu[4], r = nu[5];
    const double p = model->five_dof ? 0.0 : nu[3];
    const double *m = model->M, *d = model->D_L, *q_ = model->d_quadratic;
    /* [a; b] = M nu */
    const double a0 = m[E00] * u;
    const double a1 = m[E11] * v + m[E15] * r;
    const double a2 = m[E22] * w + m[E24] * q;
    const double b0 = m[E33] * p;
    const double b1 = m[E42] * w + m[E44] * q;
    const double b2 = m[E51] * v + m[E55] * r;
    /* C(nu) nu = [nu2 x a; nu1 x a + nu2 x b] (Fossen 2011, Thm 3.2); D(nu) nu = D_L nu + diag(d_i |nu_i|) nu */
    f[0] = -(q * a2 - r * a1) - d[E00] * u - q_[0] * fabs(u) * u;
    f[1] = -(r * a0 - p * a2) - d[E11] * v - d[E15] * r - q_[1] * fabs(v) * v;
    f[2] = -(p * a1 - q * a0) - d[E22] * w - d[E24] * q - q_[2] * fabs(w) * w;
    f[3] = -(v * a2 - w * a1 + q * b2 - r * b1) - d[E33] * p - q_[3] * fabs(p) * p;
    f[4] = -(w * a0 - u * a2 + r * b0 - p * b2) - d[E42] * w - d[E44] * q - q_[4] * fabs(q) * q;
    f[5] = -(u * a1 - v * a0 + p * b1 - q * b0) - d[E51] * v - d[E55] * r - q_[5] * fabs(r) * r;
}

/* nu_dot = M^-1 (f(nu) + tau), tau = [X, 0, 0, 0, M, N], with the body force `force` (or NULL)
 * added to f(nu) before tau (AUVModel.acceleration) */
static void acceleration(const PlantModel *model, const double nu[N_DOF], const double tau_a[3], const double *force,
                         double nu_dot[]) {
    const double *i = model->M_inv;
    double f[N_DOF];
    hydrodynamic_forces(model, nu, f);
    if (force) {
        f[0] += force[0];
        f[1] += force[1];
        f[2] += force[2];
    }
    f[0] += tau_a[0];
    f[4] += tau_a[1];
    f[5] += tau_a[2];
    nu_dot[0] = i[E00] * f[0];
    nu_dot[1] = i[E11] * f[1] + i[E15] * f[5];
    nu_dot[2] = i[E22] * f[2] + i[E24] * f[4];
    nu_dot[3] = model->five_dof ? 0.0 : i[E33] * f[3];
    nu_dot[4] = i[E42] * f[2] + i[E44] * f[4];
    nu_dot[5] = i[E51] * f[1] + i[E55] * f[5];
}

/* R(Theta)^T v: a NED vector in the body frame (kinematics.ned_to_body) */
static void ned_to_body(double phi, double theta, double psi, const double v[3], double out[3]) {
    const double cphi = cos(phi), sphi = sin(phi), cth = cos(theta), sth = sin(theta);
    const double cpsi = cos(psi), spsi = sin(psi);
    const double x1 = cpsi * v[0] + spsi * v[1];
    const double y1 = cpsi * v[1] - spsi * v[0];
    const double x2 = cth * x1 - sth * v[2];
    const double z2 = sth * x1 + cth * v[2];
    out[0] = x2;
    out[1] = cphi * y1 + sphi * z2;
    out[2] = cphi * z2 - sphi * y1;
}

int plant_still(const double v_c[3], const double a_c[3]) {
    return v_c[0] == 0.0 && v_c[1] == 0.0 && v_c[2] == 0.0 && a_c[0] == 0.0 && a_c[1] == 0.0 && a_c[2] == 0.0;
}

PlantResult plant_derivative(const PlantModel *model, const double x[N_X], const PlantInputs *in, double s,
                             double x_dot[N_X]) {
    double eta[N_DOF], nu[N_DOF];
    memcpy(eta, x, sizeof eta);
    memcpy(nu, x + N_DOF, sizeof nu);
    if (model->five_dof) { /* phi and p are read as 0 */
        eta[X_PHI] = 0.0;
        nu[X_P - N_DOF] = 0.0;
    }
    if (in->still) { /* AUVModel.derivative_list */
        if (kinematics(eta, nu, x_dot) != PLANT_OK) return PLANT_SINGULAR;
        if (model->five_dof) x_dot[X_PHI] = 0.0;
        acceleration(model, nu, in->tau, NULL, x_dot + N_DOF);
        return PLANT_OK;
    }
    /* AUVModel.derivative_in_current, the current at time s of the step */
    const double v_c[3] = {in->v_c[0] + in->a_c[0] * s, in->v_c[1] + in->a_c[1] * s, in->v_c[2] + in->a_c[2] * s};
    double c[3], a[3], dnu[N_DOF];
    ned_to_body(eta[3], eta[4], eta[5], v_c, c);
    ned_to_body(eta[3], eta[4], eta[5], in->a_c, a);
    const double p = nu[3], q = nu[4], r = nu[5], m = model->m;
    if (kinematics(eta, nu, x_dot) != PLANT_OK) return PLANT_SINGULAR;
    if (model->five_dof) x_dot[X_PHI] = 0.0;
    const double nu_r[N_DOF] = {nu[0] - c[0], nu[1] - c[1], nu[2] - c[2], p, q, r};
    const double force[3] = {-m * a[0], -m * a[1], -m * a[2]};
    acceleration(model, nu_r, in->tau, force, dnu);
    x_dot[6] = dnu[0] + (a[0] - (q * c[2] - r * c[1]));
    x_dot[7] = dnu[1] + (a[1] - (r * c[0] - p * c[2]));
    x_dot[8] = dnu[2] + (a[2] - (p * c[1] - q * c[0]));
    x_dot[9] = dnu[3], x_dot[10] = dnu[4], x_dot[11] = dnu[5];
    return PLANT_OK;
}

PlantResult plant_rk4_step(const PlantModel *model, double x[N_X], const PlantInputs *in, double s, double h,
                           double *theta) {
    double k1[N_X], k2[N_X], k3[N_X], k4[N_X], stage[N_X];
    double *k[4] = {k1, k2, k3, k4};
    const double hh = 0.5 * h, stage_factor[4] = {0.0, hh, hh, h}, stage_time[4] = {s, s + hh, s + hh, s + h};
    memcpy(stage, x, sizeof stage);
    for (int j = 0; j < 4; j++) {
        if (j > 0)
            for (int i = 0; i < N_X; i++) stage[i] = x[i] + stage_factor[j] * k[j - 1][i];
        if (plant_derivative(model, stage, in, stage_time[j], k[j]) != PLANT_OK) {
            *theta = stage[X_THETA];
            return PLANT_SINGULAR;
        }
    }
    const double h6 = h / 6.0;
    for (int i = 0; i < N_X; i++) x[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    return PLANT_OK;
}

void plant_relative_velocity(const double x[N_X], const double v_c[3], double nu_r[3]) {
    double c[3] = {0.0, 0.0, 0.0};
    if (v_c[0] == 0.0 && v_c[1] == 0.0 && v_c[2] == 0.0) {
        memcpy(nu_r, x + N_DOF, 3 * sizeof *nu_r);
        return;
    }
    ned_to_body(x[3], x[4], x[5], v_c, c);
    for (int i = 0; i < 3; i++) nu_r[i] = x[N_DOF + i] - c[i];
}

double plant_substeps_needed(double h, double max_substep) {
    const double n = ceil(h / max_substep * (1.0 - SUBSTEP_SLACK));
    return n < 1.0 ? 1.0 : n;
}

/* ------------------------------------------------------------------------------------------ */
/* The parameter rules                                                                         */
/* ------------------------------------------------------------------------------------------ */

typedef struct {
    void (*report)(void *context, const char *text);
    void *context;
    int count;
} Problems;

static void problem(Problems *problems, const char *format, const char *a, const char *b) {
    char text[1024];
    snprintf(text, sizeof text, format, a, b);
    problems->report(problems->context, text);
    problems->count++;
}

/* "<a><separator><b>..." of the values of `refs` (or "<name>=<value>, ..." with `named`) */
static void joined(const AuvRule *rule, const double real[], int names, int values, const char *separator,
                   char *out, size_t size) {
    size_t used = 0;
    out[0] = '\0';
    for (int k = 0; k < rule->n && used < size; k++) {
        char number[40] = "";
        if (values) fmu_format_double(number, sizeof number, real[rule->refs[k]]);
        used += (size_t)snprintf(out + used, size - used, "%s%s%s%s", k ? separator : "",
                                 names ? AUV_REAL_NAMES[rule->refs[k]] : "", names && values ? "=" : "", number);
    }
}

static int broken_value(int kind, double value) {
    switch (kind) {
    case AUV_RULE_FINITE: return !isfinite(value);
    case AUV_RULE_POSITIVE: return isfinite(value) && value <= 0.0;
    case AUV_RULE_NOT_POSITIVE: return isfinite(value) && value > 0.0;
    case AUV_RULE_FINITE_POSITIVE: return !(isfinite(value) && value > 0.0);
    default: return 0;
    }
}

/* a matrix rule of the vehicle parameters (VehicleParameters' matrix_problems) */
static void check_matrix(const AuvRule *rule, const double real[], Problems *problems, int broken[]) {
    double A[N_ENTRIES], largest = 0.0;
    char text[512];
    if (broken[rule->matrix]) return; /* only while the rules before it on the matrix hold */
    if (rule->matrix == AUV_MATRIX_MASS) mass_entries(&real[AUV_VR_VEHICLE], A);
    else linear_damping_entries(&real[AUV_VR_VEHICLE], A);
    for (int k = 0; k < N_ENTRIES; k++) largest = fabs(A[k]) > largest ? fabs(A[k]) : largest;
    const double scale = rule->tolerance * (largest > 1.0 ? largest : 1.0);
    int bad;
    if (rule->kind == AUV_RULE_SYMMETRIC) {
        bad = fabs(A[E15] - A[E51]) > scale || fabs(A[E24] - A[E42]) > scale;
        joined(rule, real, 1, 1, ", ", text, sizeof text);
    } else {
        const double lowest = smallest_eigenvalue(A);
        bad = rule->kind == AUV_RULE_POSITIVE_DEFINITE ? lowest <= 0.0 : lowest < -scale;
        snprintf(text, sizeof text, "%.6g", lowest);
    }
    if (bad) {
        problem(problems, rule->format, text, "");
        broken[rule->matrix] = 1;
    }
}

int plant_check_parameters(const double real[], const int boolean[], void (*report)(void *context, const char *text),
                           void *context) {
    Problems problems = {report, context, 0};
    int value_problems[AUV_RULE_GROUPS] = {0}, broken[AUV_MATRICES] = {0};
    char a[256], b[256];
    for (size_t r = 0; r < AUV_N_RULES; r++) { /* the rules on each value */
        const AuvRule *rule = &AUV_RULES[r];
        if (rule->kind == AUV_RULE_ZERO_WHEN) {
            int nonzero = 0;
            for (int k = 0; k < rule->n; k++) nonzero |= real[rule->refs[k]] != 0.0;
            if (boolean[rule->condition - AUV_VR_BOOLEAN] && nonzero) {
                joined(rule, real, 1, 0, " and ", a, sizeof a);
                joined(rule, real, 0, 1, " and ", b, sizeof b);
                problem(&problems, rule->format, a, b);
            }
            continue;
        }
        for (int k = 0; k < rule->n; k++) {
            const double value = real[rule->refs[k]];
            if (broken_value(rule->kind, value)) {
                fmu_format_double(b, sizeof b, value);
                problem(&problems, rule->format, AUV_REAL_NAMES[rule->refs[k]], b);
                value_problems[rule->group]++;
            }
        }
    }
    for (size_t r = 0; r < AUV_N_RULES; r++) /* the rules on the matrices, once the values pass */
        if (AUV_RULES[r].matrix && !value_problems[AUV_RULES[r].group])
            check_matrix(&AUV_RULES[r], real, &problems, broken);
    return problems.count;
}
