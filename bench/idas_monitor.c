/* IDAS step monitor for the EHSA DAE (a diagnostic of bench/idas_monitor.py, not part of the package).
 *
 * The DAE F(t, y, y') = [y'_x - f(x, z, p, u, t); g(x, z, p, u, t)] comes from CasADi-generated C
 * (ehsa_dae_f: the ODE and algebraic parts; ehsa_dae_j: the dense Jacobian [-f_x, -f_z; g_x, g_z]).
 * IDAS (the system's SUNDIALS, dense LU) integrates it in one-step mode and, after every step, writes
 * one record of doubles: t, the step h, the order q, the rod position and velocity (scaled states),
 * the index of the state with the largest weighted local error and that state's share of the squared
 * WRMS norm.  A second, unrecorded run in normal mode gives the CPU time of plain IDAS.
 *
 * usage: idas_monitor DATA T_END RTOL ATOL MAX_STEP MAX_ORDER OUT.bin IX IV
 * DATA: "nx nz np nu" then x0, z0, xdot0, p, u, atol factors (one line each).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <idas/idas.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>
#include "ehsa_dae.h"
#include "idas_data.h"

static int nx, nz, np_, nu;
static double *par, *inp, *fx, *fz, *work;
static casadi_int *iwork;
static const casadi_real *args[5];
static casadi_real *outs[2];

static void bind(const double *y, double *t) {
  args[0] = y; args[1] = y + nx; args[2] = par; args[3] = inp; args[4] = t;
}

static int residual(realtype t, N_Vector yy, N_Vector yp, N_Vector rr, void *data) {
  double *y = N_VGetArrayPointer(yy), *yd = N_VGetArrayPointer(yp), *r = N_VGetArrayPointer(rr);
  double tt = t;
  bind(y, &tt);
  outs[0] = fx; outs[1] = fz;
  if (ehsa_dae_f(args, outs, iwork, work, 0)) return -1;
  ehsa_pack_residual(r, yd, fx, fz, nx, nz);
  return 0;
}

static int jacobian(realtype t, realtype cj, N_Vector yy, N_Vector yp, N_Vector rr, SUNMatrix J, void *data,
                    N_Vector w1, N_Vector w2, N_Vector w3) {
  double tt = t;
  int n = nx + nz;
  bind(N_VGetArrayPointer(yy), &tt);
  outs[0] = SM_DATA_D(J);
  if (ehsa_dae_j(args, outs, iwork, work, 0)) return -1;
  for (int i = 0; i < nx; i++) SM_DATA_D(J)[i * n + i] += cj;     /* column-major: ∂r/∂y + cj·∂r/∂y' */
  return 0;
}

int main(int argc, char **argv) {
  if (argc < 10) { fprintf(stderr, "usage: idas_monitor DATA T_END RTOL ATOL MAX_STEP MAX_ORDER OUT IX IV\n"); return 2; }
  ehsa_run_data d;
  if (ehsa_read_run_data(argv[1], &d)) { fprintf(stderr, "bad data file\n"); return 2; }
  nx = d.nx; nz = d.nz; np_ = d.np; nu = d.nu; par = d.p; inp = d.u;
  double *y0 = d.y0, *yd0 = d.yd0, *fac = d.fac;
  double t_end = atof(argv[2]), rtol = atof(argv[3]), atol = atof(argv[4]), hmax = atof(argv[5]);
  int max_order = atoi(argv[6]), ix = atoi(argv[8]), iv = atoi(argv[9]);
  int n = nx + nz;
  casadi_int a1, r1, i1, w1, a2, r2, i2, w2;
  ehsa_dae_f_work(&a1, &r1, &i1, &w1);
  ehsa_dae_j_work(&a2, &r2, &i2, &w2);
  work = malloc(((w1 > w2 ? w1 : w2) + 1) * sizeof(double));
  iwork = malloc(((i1 > i2 ? i1 : i2) + 1) * sizeof(casadi_int));
  fx = malloc(nx * sizeof(double)); fz = malloc((nz + 1) * sizeof(double));
  SUNContext ctx;
  if (SUNContext_Create(NULL, &ctx)) return 3;
  FILE *out = fopen(argv[7], "wb");
  if (!out) return 3;
  for (int pass = 0; pass < 2; pass++) {            /* 0: one-step mode, recorded; 1: normal mode, timed */
    N_Vector yy = N_VNew_Serial(n, ctx), yp = N_VNew_Serial(n, ctx), av = N_VNew_Serial(n, ctx);
    N_Vector id = N_VNew_Serial(n, ctx), ew = N_VNew_Serial(n, ctx), le = N_VNew_Serial(n, ctx);
    for (int i = 0; i < n; i++) {
      NV_Ith_S(yy, i) = y0[i];
      NV_Ith_S(yp, i) = i < nx ? yd0[i] : 0.0;
      NV_Ith_S(av, i) = atol * fac[i];
      NV_Ith_S(id, i) = i < nx ? 1.0 : 0.0;
    }
    void *mem = IDACreate(ctx);
    SUNMatrix A = SUNDenseMatrix(n, n, ctx);
    SUNLinearSolver LS = SUNLinSol_Dense(yy, A, ctx);
    if (IDAInit(mem, residual, 0.0, yy, yp) || IDASVtolerances(mem, rtol, av) || IDASetLinearSolver(mem, LS, A) ||
        IDASetJacFn(mem, jacobian) || IDASetId(mem, id) || IDASetMaxStep(mem, hmax) ||
        IDASetMaxOrd(mem, max_order) || IDASetMaxNumSteps(mem, 100000000L) || IDASetStopTime(mem, t_end)) {
      fprintf(stderr, "IDAS set-up failed\n");
      return 3;
    }
    clock_t c0 = clock();
    double t = 0.0;
    int flag = IDACalcIC(mem, IDA_YA_YDP_INIT, 1e-6);
    if (flag < 0) { fprintf(stderr, "IDACalcIC flag %d\n", flag); return 4; }
    while (t < t_end) {
      flag = IDASolve(mem, t_end, &t, yy, yp, pass == 0 ? IDA_ONE_STEP : IDA_NORMAL);
      if (flag < 0) { fprintf(stderr, "IDASolve flag %d at t = %g\n", flag, t); return 4; }
      if (pass == 0) {
        double h, ss = 0.0, emax = -1.0;
        int q, imax = 0;
        IDAGetLastStep(mem, &h);
        IDAGetLastOrder(mem, &q);
        IDAGetErrWeights(mem, ew);
        IDAGetEstLocalErrors(mem, le);
        for (int i = 0; i < n; i++) {         /* every component: IDAS's test includes the algebraic ones */
          double e = fabs(NV_Ith_S(le, i) * NV_Ith_S(ew, i));
          ss += e * e;
          if (e > emax) { emax = e; imax = i; }
        }
        double rec[7] = {t, h, (double)q, NV_Ith_S(yy, ix), NV_Ith_S(yy, iv), (double)imax,
                         ss > 0 ? emax * emax / ss : 0.0};
        fwrite(rec, sizeof(double), 7, out);
      }
      if (flag == IDA_TSTOP_RETURN) break;
    }
    double cpu = (double)(clock() - c0) / CLOCKS_PER_SEC;
    long ns, nre, nje, nef, nni, nnf;
    IDAGetNumSteps(mem, &ns); IDAGetNumResEvals(mem, &nre); IDAGetNumJacEvals(mem, &nje);
    IDAGetNumErrTestFails(mem, &nef); IDAGetNumNonlinSolvIters(mem, &nni); IDAGetNumNonlinSolvConvFails(mem, &nnf);
    if (pass == 1)
      printf("{\"nsteps\": %ld, \"nres\": %ld, \"njac\": %ld, \"netfails\": %ld, \"nniters\": %ld, \"nncfails\": %ld, "
             "\"cpu_s\": %.6f}\n", ns, nre, nje, nef, nni, nnf, cpu);
    IDAFree(&mem); SUNLinSolFree(LS); SUNMatDestroy(A);
    N_VDestroy(yy); N_VDestroy(yp); N_VDestroy(av); N_VDestroy(id); N_VDestroy(ew); N_VDestroy(le);
  }
  fclose(out);
  SUNContext_Free(&ctx);
  return 0;
}
