/* The data file and the residual layout of the bench's C programs over the EHSA DAE (idas_monitor.c, idas_driver.c).
 *
 * "nx nz np nu" on the first line, then one line each: x0 (nx + nz values: states and algebraic variables),
 * xdot0 (nx), p (np: the parameters, or the hoisted parameter terms), u (nu), atol factors (nx + nz).
 */
#ifndef EHSA_IDAS_DATA_H
#define EHSA_IDAS_DATA_H
#include <stdio.h>
#include <stdlib.h>

typedef struct {
  int nx, nz, np, nu;
  double *y0, *yd0, *p, *u, *fac;
} ehsa_run_data;

static int ehsa_read_vec(FILE *f, double *a, int n) {
  for (int i = 0; i < n; i++)
    if (fscanf(f, "%lf", &a[i]) != 1) return 1;
  return 0;
}

/* 0 on success; the arrays are allocated (one spare element each, so empty vectors are valid pointers). */
static int ehsa_read_run_data(const char *path, ehsa_run_data *d) {
  FILE *f = fopen(path, "r");
  if (!f || fscanf(f, "%d %d %d %d", &d->nx, &d->nz, &d->np, &d->nu) != 4) {
    if (f) fclose(f);
    return 1;
  }
  int n = d->nx + d->nz;
  d->y0 = malloc((n + 1) * sizeof(double));
  d->yd0 = calloc(n + 1, sizeof(double));
  d->p = malloc((d->np + 1) * sizeof(double));
  d->u = malloc((d->nu + 1) * sizeof(double));
  d->fac = malloc((n + 1) * sizeof(double));
  int bad = ehsa_read_vec(f, d->y0, n) || ehsa_read_vec(f, d->yd0, d->nx) || ehsa_read_vec(f, d->p, d->np) ||
            ehsa_read_vec(f, d->u, d->nu) || ehsa_read_vec(f, d->fac, n);
  fclose(f);
  return bad;
}

/* The residual of F(t, y, y') = [y'_x - f; g] from the generated ODE part f and algebraic part g. */
static void ehsa_pack_residual(double *r, const double *yd, const double *f, const double *g, int nx, int nz) {
  for (int i = 0; i < nx; i++) r[i] = yd[i] - f[i];
  for (int i = 0; i < nz; i++) r[nx + i] = g[i];
}
#endif
