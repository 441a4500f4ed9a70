/* sim_plant.h — one handle over the five plant models, as the closed-loop runner sees them.
 *
 * A plant has a state vector x (layout per model, see each header), generalized coordinates q
 * with rates q' (what encoders and tachometers see), one input u (force, torque or voltage), and
 * a step function that advances x by h under constant u (the actuator is a zero-order hold).
 *
 *   model            coordinates q                     input           step method
 *   two_mass         x1, x2 [m]                        F [N]           RK4 + stick/slip events
 *   flexible_joint   theta1, theta2 [rad] (Eq. 30-31)  V [V]           RK4
 *   motion_stage     X [m]                             u [N]           ETDRK4 (stiff bristles)
 *   two_link_arm     theta1, theta2 [rad] (absolute)   T_m [N·m]       RK4
 *   linear           q_1..q_n                          u               RK4
 */
#ifndef SIM_PLANT_H
#define SIM_PLANT_H

#include <stdbool.h>

#include "sim_flexible_joint.h"
#include "sim_linear.h"
#include "sim_motion_stage.h"
#include "sim_rk4.h"
#include "sim_two_link_arm.h"
#include "sim_two_mass.h"
#include "tau/tau_err.h"

typedef enum {
    SIM_PLANT_TWO_MASS = 0,
    SIM_PLANT_FLEXIBLE_JOINT = 1,
    SIM_PLANT_MOTION_STAGE = 2,
    SIM_PLANT_TWO_LINK_ARM = 3,
    SIM_PLANT_LINEAR = 4,
} sim_plant_kind_t;

#define SIM_MAX_COORDS SIM_LINEAR_MAX_N

/* Model parameters (SI, see each model's header); only the member named by kind is read. */
typedef struct {
    int kind; /* sim_plant_kind_t */
    sim_two_mass_t two_mass;
    sim_flexible_joint_t flexible_joint;
    sim_motion_stage_t motion_stage;
    sim_two_link_arm_t two_link_arm;
    sim_linear_t linear;
} sim_plant_params_t;

typedef struct {
    int kind;
    int n_states;
    int n_coords;
    double x[SIM_MAX_STATES];
    int mode; /* discrete state: two_mass stick/slip mode; unused by the others */
    sim_plant_params_t params;
    sim_flexible_joint_cache_t fj;
    sim_linear_cache_t lin;
} sim_plant_t;

/* Fill every member of *pp with the papers' defaults; kind = SIM_PLANT_TWO_MASS. */
void sim_plant_defaults(sim_plant_params_t *pp);

/* Set up the plant at q0, qd0 (n_coords values each; NULL = zeros). TAU_ERR_RANGE for an
 * unknown kind, TAU_ERR_CONFIG for non-physical parameters (non-positive mass, inertia, or
 * resistance, negative friction, fs < fc, singular M, ...). */
tau_err_t sim_plant_init(sim_plant_t *p, const sim_plant_params_t *pp, const double *q0,
                         const double *qd0);

/* Advance the state by h [s] under constant input u, with `substeps` equal sub-steps. */
void sim_plant_advance(sim_plant_t *p, double u, double h, int substeps);

/* Generalized coordinates and their rates (n_coords each). */
void sim_plant_coords(const sim_plant_t *p, double *q, double *qd);

/* True if every state is finite and |x_i| <= bound. */
bool sim_plant_ok(const sim_plant_t *p, double bound);

/* Mechanical energy [J] for two_mass, two_link_arm and linear; NaN for the others. */
double sim_plant_energy(const sim_plant_t *p);

/* Short name ("two_mass", ...) of a kind, or NULL. */
const char *sim_plant_name(int kind);

#endif /* SIM_PLANT_H */
