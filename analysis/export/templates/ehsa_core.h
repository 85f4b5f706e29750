/* ehsa_core.h -- numerical core around the CasADi-generated EHSA functions (ehsa project, issue 13).
 *
 * Solves the algebraic variables of the semi-explicit index-1 DAE  x' = f(x,z,u,p,t), 0 = g(x,z,u,p,t)
 * by Newton's method on the generated residual and Jacobian, finds the initial equilibrium, and takes
 * fixed steps of the 2-stage Radau IIA method (order 3, L-stable).  All states are the model's scaled
 * states (physical = scaled * ehsa_x_scale).  Plain C99, no dependency beyond libm.
 */
#ifndef EHSA_CORE_H
#define EHSA_CORE_H

#include "ehsa_config.h"

#define EHSA_NW (EHSA_NX + EHSA_NZ)            /* unknowns of the steady problem */
#define EHSA_NWI (EHSA_NS * EHSA_NW)           /* unknowns of one implicit step */

typedef struct {
    double p[EHSA_NP];          /* parameters, registry order, SI */
    double u[EHSA_NU];          /* x_set [m], scas [-], f_ext [N], set-point sine amplitude [m], frequency [Hz], phase [rad] */
    double x[EHSA_NX];          /* scaled differential states */
    double z[EHSA_NZ];          /* scaled algebraic variables (last solution: Newton's warm start) */
    double t;                   /* time [s] */
    double h;                   /* length of the step being taken [s] */
    /* statistics */
    long n_steps, n_newton, n_rejected;
    /* CasADi work arrays */
    const double *arg[EHSA_SZ_ARG];
    double *res[EHSA_SZ_RES];
    int iw[EHSA_SZ_IW];
    double w[EHSA_SZ_W];
    /* Newton work */
    double J[EHSA_NWI * EHSA_NWI];
    double r[EHSA_NWI], rt[EHSA_NWI], dw[EHSA_NWI], wt[EHSA_NWI], W[EHSA_NWI], pa[EHSA_NP], ua[EHSA_NU];
    int piv[EHSA_NWI];
} ehsa_core;

/* defaults: registry parameters, the stored equilibrium at x_set = 0 (SCAS on, no external force) */
void ehsa_core_init(ehsa_core *c);
/* solve g(x,z) = 0 for z at the current x, u, p, t (warm start from c->z); 0 on success */
int ehsa_solve_alg(ehsa_core *c);
/* scaled state rates at the current point (solves z first); 0 on success */
int ehsa_rates(ehsa_core *c, double *xdot);
/* the exported outputs (SI) at the current point (solves z first); 0 on success */
int ehsa_outputs(ehsa_core *c, double *y);
/* equilibrium at the inputs u_eq and the current p (steady residual), from the stored one, with a
 * continuation in the parameters and inputs if the direct Newton iteration fails; sets c->x and c->z;
 * 0 on success */
int ehsa_equilibrium(ehsa_core *c, const double *u_eq);
/* one Radau IIA step of length h from (c->t, c->x) with the inputs held; 0 on success (state advanced) */
int ehsa_step(ehsa_core *c, double h);
/* advance by H with steps of at most h_max, halving a step whose Newton iteration fails (up to 2^-12);
 * 0 on success */
int ehsa_advance(ehsa_core *c, double H, double h_max);

#endif
