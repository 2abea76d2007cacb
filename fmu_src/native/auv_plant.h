/* auv_plant.h: the mathematics of the native plant (auv_plant.c), apart from any FMI: the model
 * of auv_model in the same operations and the same order, so that the native plant and the
 * Python plant agree to the last bit. */
#ifndef AUV_PLANT_H
#define AUV_PLANT_H

#include <stddef.h>

#define N_DOF 6
#define N_X 12 /* x = [eta, nu] */
/* positions in x of the components the 5-DOF reduction removes, and of theta */
#define X_PHI 3
#define X_THETA 4
#define X_P (N_DOF + 3)

/* The coefficients of the model, built once from the parameters (AUVModel.__init__): the
 * entries of M, D_L and M^-1 on their blocks (u), (p), (v, r), (w, q), in the order of
 * auv_model.parameters.BLOCK_ENTRIES, the quadratic damping coefficients and the mass m. */
typedef struct {
    double M[10];
    double D_L[10];
    double d_quadratic[N_DOF];
    double M_inv[10];
    double m;
    int five_dof;
} PlantModel;

/* The inputs of the model: tau_a = (X, M, N) and the ocean current (NED), its velocity v_c at
 * the time s = 0 of the step and its rate a_c, held over the step: v_c(s) = v_c + a_c s (model
 * exchange: the current now, s = 0). With all six components exactly 0 (`still`) the model is
 * the still-water one (AUVModel.advance). */
typedef struct {
    double tau[3];
    double v_c[3];
    double a_c[3];
    int still;
} PlantInputs;

typedef enum { PLANT_OK, PLANT_SINGULAR } PlantResult;

/* Build the model from the vehicle parameters (in the order of auv_model.parameter_table());
 * 0 if M cannot be inverted. */
int plant_build(PlantModel *model, const double vehicle[], int five_dof);

/* Whether v_c and a_c are exactly 0: the still-water equations (auv_model.kinetics._zero). */
int plant_still(const double v_c[3], const double a_c[3]);

/* x_dot of x = [eta, nu] at time s of the step (AUVModel.derivative_list in still water,
 * AUVModel.derivative_in_current in v_c(s)); PLANT_SINGULAR at theta = +-90 deg. */
PlantResult plant_derivative(const PlantModel *model, const double x[N_X], const PlantInputs *in, double s,
                             double x_dot[N_X]);

/* One classical RK4 step of size h from time s of the step (integrators.rk4_step), x overwritten
 * with the new state; on a singularity, *theta is the pitch angle of the offending stage. */
PlantResult plant_rk4_step(const PlantModel *model, double x[N_X], const PlantInputs *in, double s, double h,
                           double *theta);

/* The body velocity through the water nu_1 - R(Theta)^T v_c of the state x in the current v_c
 * (kinetics.relative_velocity): nu_1 itself, exactly, in still water. */
void plant_relative_velocity(const double x[N_X], const double v_c[3], double nu_r[3]);

/* n = max(1, ceil(h / max_substep * (1 - 1e-9))) (integrators.substep_count), as a double: the
 * caller compares it with its limit (plant setting max_substeps) before it takes the steps. */
double plant_substeps_needed(double h, double max_substep);

/* Check the parameters against the rules of auv_model.parameters (auv_plant_rules.h, generated
 * from its tables): `real` and `boolean` hold every variable by value reference (booleans from
 * AUV_VR_BOOLEAN on); each broken rule is given to `report` as a message. The count of them. */
int plant_check_parameters(const double real[], const int boolean[], void (*report)(void *context, const char *text),
                           void *context);

#endif /* AUV_PLANT_H */
