/* ehsa_core.c -- see ehsa_core.h.  Newton's method with a backtracking line search on ||r||^2,
 * LU factorisation with partial pivoting (column-major, as CasADi writes dense matrices). */
#include <math.h>
#include <string.h>
#include "ehsa_core.h"
#include "ehsa_model.h"

typedef int (*ehsa_resfn)(ehsa_core *c, const double *w, double *r, double *J);

static int finite_vec(int n, const double *v) {
    int i;
    for (i = 0; i < n; ++i) if (!isfinite(v[i])) return 0;
    return 1;
}

static double norm_inf(int n, const double *v) {
    double m = 0.0;
    int i;
    for (i = 0; i < n; ++i) if (fabs(v[i]) > m) m = fabs(v[i]);
    return m;
}

static double norm2sq(int n, const double *v) {
    double s = 0.0;
    int i;
    for (i = 0; i < n; ++i) s += v[i] * v[i];
    return s;
}

/* solve A x = b in place (A n x n column-major, overwritten by its LU factors; b becomes x); 0 if regular */
static int lu_solve(int n, double *A, double *b, int *piv) {
    int i, j, k;
    for (k = 0; k < n; ++k) {
        int p = k;
        double m = fabs(A[k + k * n]);
        for (i = k + 1; i < n; ++i) if (fabs(A[i + k * n]) > m) { m = fabs(A[i + k * n]); p = i; }
        if (m == 0.0 || !isfinite(m)) return 1;
        piv[k] = p;
        if (p != k) {
            for (j = 0; j < n; ++j) { double t = A[k + j * n]; A[k + j * n] = A[p + j * n]; A[p + j * n] = t; }
            { double t = b[k]; b[k] = b[p]; b[p] = t; }
        }
        for (i = k + 1; i < n; ++i) {
            double l = A[i + k * n] / A[k + k * n];
            A[i + k * n] = l;
            if (l != 0.0) {
                for (j = k + 1; j < n; ++j) A[i + j * n] -= l * A[k + j * n];
                b[i] -= l * b[k];
            }
        }
    }
    for (i = n - 1; i >= 0; --i) {
        double s = b[i];
        for (j = i + 1; j < n; ++j) s -= A[i + j * n] * b[j];
        b[i] = s / A[i + i * n];
    }
    return 0;
}

/* damped Newton iteration on fn(w) = 0, w (length n) updated in place; 0 when ||r||_inf <= tol */
static int newton(ehsa_core *c, int n, double *w, ehsa_resfn fn, double tol, int max_iter) {
    int it, i;
    double f0, f1, lam;
    if (fn(c, w, c->r, NULL) || !finite_vec(n, c->r)) return 1;
    for (it = 0; it < max_iter; ++it) {
        if (norm_inf(n, c->r) <= tol) return 0;
        if (fn(c, w, c->r, c->J)) return 1;
        for (i = 0; i < n; ++i) c->dw[i] = -c->r[i];
        if (lu_solve(n, c->J, c->dw, c->piv) || !finite_vec(n, c->dw)) return 1;
        c->n_newton++;
        f0 = norm2sq(n, c->r);
        lam = 1.0;
        for (;;) {
            for (i = 0; i < n; ++i) c->wt[i] = w[i] + lam * c->dw[i];
            if (fn(c, c->wt, c->rt, NULL) == 0 && finite_vec(n, c->rt)) {
                f1 = norm2sq(n, c->rt);
                if (f1 <= (1.0 - 1e-4 * lam) * f0 || norm_inf(n, c->rt) <= tol) break;
            }
            lam *= 0.5;
            if (lam < 1.0 / 1024.0) return 1;
        }
        memcpy(w, c->wt, sizeof(double) * n);
        memcpy(c->r, c->rt, sizeof(double) * n);
    }
    return norm_inf(n, c->r) <= tol ? 0 : 1;
}

/* ---- algebraic variables ---------------------------------------------------------------------- */
static int res_alg(ehsa_core *c, const double *zz, double *r, double *J) {
    c->arg[0] = c->x; c->arg[1] = zz; c->arg[2] = c->u; c->arg[3] = c->p; c->arg[4] = &c->t;
    c->res[0] = r;
    if (ehsa_g(c->arg, c->res, c->iw, c->w, 0)) return 1;
    if (J) {
        c->res[0] = J;
        if (ehsa_gz(c->arg, c->res, c->iw, c->w, 0)) return 1;
    }
    return 0;
}

int ehsa_solve_alg(ehsa_core *c) {
    double zz[EHSA_NZ > 0 ? EHSA_NZ : 1];
    if (EHSA_NZ == 0) return 0;
    memcpy(zz, c->z, sizeof(double) * EHSA_NZ);
    if (newton(c, EHSA_NZ, zz, res_alg, EHSA_TOL_ALG, 50)) return 1;
    memcpy(c->z, zz, sizeof(double) * EHSA_NZ);
    return 0;
}

int ehsa_rates(ehsa_core *c, double *xdot) {
    if (ehsa_solve_alg(c)) return 1;
    c->arg[0] = c->x; c->arg[1] = c->z; c->arg[2] = c->u; c->arg[3] = c->p; c->arg[4] = &c->t;
    c->res[0] = xdot;
    return ehsa_f(c->arg, c->res, c->iw, c->w, 0) || !finite_vec(EHSA_NX, xdot);
}

int ehsa_outputs(ehsa_core *c, double *y) {
    if (ehsa_solve_alg(c)) return 1;
    c->arg[0] = c->x; c->arg[1] = c->z; c->arg[2] = c->u; c->arg[3] = c->p; c->arg[4] = &c->t;
    c->res[0] = y;
    return ehsa_y(c->arg, c->res, c->iw, c->w, 0) || !finite_vec(EHSA_NY, y);
}

/* ---- equilibrium ---------------------------------------------------------------------------------- */
static int res_steady(ehsa_core *c, const double *w, double *r, double *J) {
    c->arg[0] = w; c->arg[1] = c->ua; c->arg[2] = c->pa;
    c->res[0] = r;
    if (ehsa_ss(c->arg, c->res, c->iw, c->w, 0)) return 1;
    if (J) {
        c->res[0] = J;
        if (ehsa_ssj(c->arg, c->res, c->iw, c->w, 0)) return 1;
    }
    return 0;
}

int ehsa_equilibrium(ehsa_core *c, const double *u_eq) {
    double w[EHSA_NW], wgood[EHSA_NW];
    double lam = 0.0, dlam = 1.0;
    int i;
    memcpy(w, ehsa_x0, sizeof(double) * EHSA_NX);
    memcpy(w + EHSA_NX, ehsa_z0, sizeof(double) * EHSA_NZ);
    /* continuation from the stored equilibrium (lam = 0: stored parameters and inputs) to the requested
     * ones (lam = 1); a direct step first, the step halved on failure */
    memcpy(wgood, w, sizeof(w));
    while (lam < 1.0) {
        double l1 = lam + dlam > 1.0 ? 1.0 : lam + dlam;
        for (i = 0; i < EHSA_NP; ++i) c->pa[i] = ehsa_p_default[i] + l1 * (c->p[i] - ehsa_p_default[i]);
        for (i = 0; i < EHSA_NU; ++i) c->ua[i] = ehsa_u0[i] + l1 * (u_eq[i] - ehsa_u0[i]);
        memcpy(w, wgood, sizeof(w));
        if (newton(c, EHSA_NW, w, res_steady, EHSA_TOL_STEADY, 60) == 0) {
            memcpy(wgood, w, sizeof(w));
            lam = l1;
            dlam *= 2.0;
        } else {
            dlam *= 0.25;
            if (dlam < 1e-4) return 1;
        }
    }
    memcpy(c->x, wgood, sizeof(double) * EHSA_NX);
    memcpy(c->z, wgood + EHSA_NX, sizeof(double) * EHSA_NZ);
    return 0;
}

/* ---- implicit step ---------------------------------------------------------------------------------- */
static int res_irk(ehsa_core *c, const double *W, double *r, double *J) {
    c->arg[0] = W; c->arg[1] = c->x; c->arg[2] = c->u; c->arg[3] = c->p; c->arg[4] = &c->t; c->arg[5] = &c->h;
    c->res[0] = r;
    if (ehsa_irk(c->arg, c->res, c->iw, c->w, 0)) return 1;
    if (J) {
        c->res[0] = J;
        if (ehsa_irkj(c->arg, c->res, c->iw, c->w, 0)) return 1;
    }
    return 0;
}

int ehsa_step(ehsa_core *c, double h) {
    int s;
    for (s = 0; s < EHSA_NS; ++s) {           /* predictor: the stages at the current point */
        memcpy(c->W + s * EHSA_NW, c->x, sizeof(double) * EHSA_NX);
        memcpy(c->W + s * EHSA_NW + EHSA_NX, c->z, sizeof(double) * EHSA_NZ);
    }
    c->h = h;
    if (newton(c, EHSA_NWI, c->W, res_irk, EHSA_TOL_STEP, 12)) {
        c->n_rejected++;
        return 1;
    }
    /* stiffly accurate: the last stage is the new point */
    memcpy(c->x, c->W + (EHSA_NS - 1) * EHSA_NW, sizeof(double) * EHSA_NX);
    memcpy(c->z, c->W + (EHSA_NS - 1) * EHSA_NW + EHSA_NX, sizeof(double) * EHSA_NZ);
    c->t += h;
    c->n_steps++;
    return 0;
}

static int advance_rec(ehsa_core *c, double h, int depth) {
    double x_save[EHSA_NX], z_save[EHSA_NZ > 0 ? EHSA_NZ : 1], t_save = c->t;
    memcpy(x_save, c->x, sizeof(x_save));
    memcpy(z_save, c->z, sizeof(double) * EHSA_NZ);
    if (ehsa_step(c, h) == 0) return 0;
    memcpy(c->x, x_save, sizeof(x_save));
    memcpy(c->z, z_save, sizeof(double) * EHSA_NZ);
    c->t = t_save;
    if (depth >= 12) return 1;
    if (advance_rec(c, 0.5 * h, depth + 1)) return 1;
    return advance_rec(c, 0.5 * h, depth + 1);
}

int ehsa_advance(ehsa_core *c, double H, double h_max) {
    int n = (int)ceil(H / h_max - 1e-9), k;
    double t_end = c->t + H, h;
    if (n < 1) n = 1;
    h = H / n;
    for (k = 0; k < n; ++k) {
        if (k == n - 1) h = t_end - c->t;   /* land exactly on the communication point */
        if (advance_rec(c, h, 0)) return 1;
    }
    return 0;
}

void ehsa_core_init(ehsa_core *c) {
    memset(c, 0, sizeof(*c));
    memcpy(c->p, ehsa_p_default, sizeof(c->p));
    memcpy(c->u, ehsa_u0, sizeof(c->u));
    memcpy(c->x, ehsa_x0, sizeof(c->x));
    memcpy(c->z, ehsa_z0, sizeof(double) * EHSA_NZ);
}
