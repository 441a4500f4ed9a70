/* sim_motion_stage.h — precision motion stage: a mass on a rail with LuGre friction (Gupta, Wang &
 * Barry 2020, Eqs. 1, 6, 7, 9), in dimensional form:
 *
 *     mt X'' = u - F_f,     F_f = sigma0 z + sigma1 z' + sigma2 X',
 *     z' = X' - sigma0 |X'| z / g(X'),     g(V) = fc + (fs - fc) exp(-a_t |V|)   (Eq. 9).
 *
 * The paper states the parameters in its nondimensional groups (Eq. 10, Table 1) with the scales
 * omega0 = sqrt(kp* / mt) = 115.5 rad/s and X0 = 0.00073 m; sim_motion_stage_from_table() turns them
 * into SI values for a stage of mass mt (the paper gives no mass; mt = 1 kg by default):
 * sigma0_SI = sigma0 mt omega0^2, sigma1,2_SI = sigma1,2 mt omega0, f_SI = f mt X0 omega0^2,
 * a_t = a / (omega0 X0).
 *
 * Integration. The bristle state is stiff: its relaxation rate lambda = sigma0 |V| / g(V) reaches
 * 4e4 1/s at 0.1 m/s with the Table 1 values, far beyond what RK4 at a 0.1 ms step tolerates
 * (|lambda h| < 2.8). sim_motion_stage_step() uses ETDRK4 (Cox & Matthews 2002) with the linear
 * part L = diag(0, 0, -lambda(V_n)) frozen at the start of each step: the z relaxation is then
 * integrated exactly (exponentially) whatever lambda h is, the steady slip state z = g/sigma0 is
 * a fixed point of the scheme, and for X and V the scheme reduces to classical RK4. What is left
 * explicit is the change of lambda within the step and the V-z coupling through sigma1 z'; the
 * step is split (recursively halved) until both stay below 0.5 in units of 1/h.
 *
 * State x = [X [m], X' [m/s], z [m]]; input u [N], clamped to +-u_max when u_max > 0.
 */
#ifndef SIM_MOTION_STAGE_H
#define SIM_MOTION_STAGE_H

#define SIM_MOTION_STAGE_N 3

typedef struct {
    double mt;     /* stage mass [kg] */
    double sigma0; /* bristle stiffness [N/m] */
    double sigma1; /* bristle micro-damping [N·s/m] */
    double sigma2; /* viscous friction [N·s/m] */
    double fc;     /* Coulomb friction force [N] */
    double fs;     /* static (break-away) friction force [N] */
    double a_t;    /* Stribeck slope parameter a~ [s/m] */
    double u_max;  /* actuator force limit [N]; 0 = none */
} sim_motion_stage_t;

/* Table 1 of the paper (omega0 = 115.5 rad/s, X0 = 0.00073 m, sigma0 = 110, sigma1 = 1.37,
 * sigma2 = 0.0823, fs = 0.44, fc = 0.35, a = 2.5) for mt = 1 kg, no force limit. */
void sim_motion_stage_defaults(sim_motion_stage_t *p);

/* SI parameters from the nondimensional groups of Eq. 10 for a stage of mass mt [kg];
 * omega0 [rad/s], X0 [m], the rest nondimensional. */
void sim_motion_stage_from_table(sim_motion_stage_t *p, double mt, double omega0, double X0,
                                 double sigma0, double sigma1, double sigma2, double fc, double fs,
                                 double a);

/* Stribeck curve g(V) [N]. */
double sim_motion_stage_g(const sim_motion_stage_t *p, double V);

/* dx = f(x, u), the full right-hand side (for reference solutions and tests). */
void sim_motion_stage_derivs(const void *params, const double *x, double u, double *dx);

/* Friction force F_f [N] at state x. */
double sim_motion_stage_friction(const sim_motion_stage_t *p, const double *x);

/* Advance x by h [s] under constant u with the ETDRK4 scheme above. */
void sim_motion_stage_step(const sim_motion_stage_t *p, double *x, double u, double h);

/* n equal sub-steps of sim_motion_stage_step over h [s] (n >= 1). */
void sim_motion_stage_advance(const sim_motion_stage_t *p, double *x, double u, double h, int n);

#endif /* SIM_MOTION_STAGE_H */
