/* A plain C driver of IDAS over the EHSA DAE: what an integration costs without CasADi's integrator wrapper
 * (a diagnostic of bench/idas_monitor.py, not part of the package).
 *
 * The same DAE that simulate() hands IDAS — the parameter-only terms hoisted (their values q are computed once,
 * in Python), F(t, y, y') = [y'_x - f(x, z, q, u, t); g(x, z, q, u, t)] — as CasADi-generated C: ehsa_drv_f
 * (ODE and algebraic parts), ehsa_drv_j (the sparse Newton matrix dF/dy + cj·dF/dy', CSC, the cj entries on
 * the differential diagonal) and ehsa_drv_jd (the same, dense).  The system's SUNDIALS IDAS integrates it in
 * normal mode with KLU (sparse LU, LINSOL=1) or its dense LU (LINSOL=0), simulate()'s tolerances, per-state
 * atol and largest step; REPS runs, the smallest CPU time is printed with IDAS's statistics as one JSON line.
 *
 * usage: idas_driver DATA T_END RTOL ATOL MAX_STEP LINSOL REPS [IX]  (IX: the state printed at T_END, scaled)
 * DATA: "nx nz nq nu" then x0, z0, xdot0, q, u, atol factors (one line each).
 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <idas/idas.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunlinsol/sunlinsol_klu.h>
#include <sunmatrix/sunmatrix_dense.h>
#include <sunmatrix/sunmatrix_sparse.h>
#include "ehsa_drv.h"
#include "idas_data.h"

static int nx, nz, nq, nu;
static double *q, *inp, *fx, *fz, *work, cj_arg, t_arg;
static casadi_int *iwork;
static const casadi_real *args[6];
static casadi_real *outs[2];

static void bind(N_Vector yy, realtype t, realtype cj) {
  double *y = N_VGetArrayPointer(yy);
  t_arg = t; cj_arg = cj;
  args[0] = y; args[1] = y + nx; args[2] = q; args[3] = inp; args[4] = &t_arg; args[5] = &cj_arg;
}

static int residual(realtype t, N_Vector yy, N_Vector yp, N_Vector rr, void *data) {
  double *yd = N_VGetArrayPointer(yp), *r = N_VGetArrayPointer(rr);
  bind(yy, t, 0.0);
  outs[0] = fx; outs[1] = fz;
  if (ehsa_drv_f(args, outs, iwork, work, 0)) return -1;
  ehsa_pack_residual(r, yd, fx, fz, nx, nz);
  return 0;
}

static int jac_sparse(realtype t, realtype cj, N_Vector yy, N_Vector yp, N_Vector rr, SUNMatrix J, void *data,
                      N_Vector w1, N_Vector w2, N_Vector w3) {
  const casadi_int *sp = ehsa_drv_j_sparsity_out(0);   /* nrow, ncol, colind[ncol+1], row[nnz] */
  int n = nx + nz;
  for (int j = 0; j <= n; j++) SM_INDEXPTRS_S(J)[j] = sp[2 + j];     /* IDAS zeroes the pattern too */
  for (int k = 0; k < sp[2 + n]; k++) SM_INDEXVALS_S(J)[k] = sp[3 + n + k];
  bind(yy, t, cj);
  outs[0] = SM_DATA_S(J);
  return ehsa_drv_j(args, outs, iwork, work, 0) ? -1 : 0;
}

static int jac_dense(realtype t, realtype cj, N_Vector yy, N_Vector yp, N_Vector rr, SUNMatrix J, void *data,
                     N_Vector w1, N_Vector w2, N_Vector w3) {
  bind(yy, t, cj);
  outs[0] = SM_DATA_D(J);
  return ehsa_drv_jd(args, outs, iwork, work, 0) ? -1 : 0;
}

int main(int argc, char **argv) {
  if (argc < 8) { fprintf(stderr, "usage: idas_driver DATA T_END RTOL ATOL MAX_STEP LINSOL REPS\n"); return 2; }
  ehsa_run_data d;
  if (ehsa_read_run_data(argv[1], &d)) { fprintf(stderr, "bad data file\n"); return 2; }
  nx = d.nx; nz = d.nz; nq = d.np; nu = d.nu; q = d.p; inp = d.u;
  double *y0 = d.y0, *yd0 = d.yd0, *fac = d.fac;
  double t_end = atof(argv[2]), rtol = atof(argv[3]), atol = atof(argv[4]), hmax = atof(argv[5]);
  int klu = atoi(argv[6]), reps = atoi(argv[7]), ix = argc > 8 ? atoi(argv[8]) : 0, n = nx + nz;
  casadi_int sz_arg, sz_res, sz_iw = 0, sz_w = 0, a, r, iw, w;
  ehsa_drv_f_work(&sz_arg, &sz_res, &iw, &w); sz_iw = iw; sz_w = w;
  ehsa_drv_j_work(&a, &r, &iw, &w); if (iw > sz_iw) sz_iw = iw; if (w > sz_w) sz_w = w;
  ehsa_drv_jd_work(&a, &r, &iw, &w); if (iw > sz_iw) sz_iw = iw; if (w > sz_w) sz_w = w;
  work = malloc((sz_w + 1) * sizeof(double)); iwork = malloc((sz_iw + 1) * sizeof(casadi_int));
  fx = malloc(nx * sizeof(double)); fz = malloc((nz + 1) * sizeof(double));
  casadi_int nnz = ehsa_drv_j_sparsity_out(0)[2 + n];
  SUNContext ctx;
  if (SUNContext_Create(NULL, &ctx)) return 3;
  double best = 1e300, x_end = 0.0;
  long ns = 0, nre = 0, nje = 0, nef = 0, nni = 0, nnf = 0;
  for (int rep = 0; rep < reps; rep++) {
    N_Vector yy = N_VNew_Serial(n, ctx), yp = N_VNew_Serial(n, ctx), av = N_VNew_Serial(n, ctx), id = N_VNew_Serial(n, ctx);
    for (int i = 0; i < n; i++) {
      NV_Ith_S(yy, i) = y0[i];
      NV_Ith_S(yp, i) = i < nx ? yd0[i] : 0.0;
      NV_Ith_S(av, i) = atol * fac[i];
      NV_Ith_S(id, i) = i < nx ? 1.0 : 0.0;
    }
    void *mem = IDACreate(ctx);
    SUNMatrix A = klu ? SUNSparseMatrix(n, n, nnz, CSC_MAT, ctx) : SUNDenseMatrix(n, n, ctx);
    SUNLinearSolver LS = klu ? SUNLinSol_KLU(yy, A, ctx) : SUNLinSol_Dense(yy, A, ctx);
    if (IDAInit(mem, residual, 0.0, yy, yp) || IDASVtolerances(mem, rtol, av) || IDASetLinearSolver(mem, LS, A) ||
        IDASetJacFn(mem, klu ? jac_sparse : jac_dense) || IDASetId(mem, id) || IDASetMaxStep(mem, hmax) ||
        IDASetMaxNumSteps(mem, 100000000L) || IDASetStopTime(mem, t_end)) {
      fprintf(stderr, "IDAS set-up failed\n");
      return 3;
    }
    clock_t c0 = clock();
    double t = 0.0;
    int flag = IDACalcIC(mem, IDA_YA_YDP_INIT, 1e-6);
    if (flag >= 0) flag = IDASolve(mem, t_end, &t, yy, yp, IDA_NORMAL);
    double cpu = (double)(clock() - c0) / CLOCKS_PER_SEC;
    if (flag < 0) { fprintf(stderr, "IDAS flag %d at t = %g\n", flag, t); return 4; }
    if (cpu < best) best = cpu;
    IDAGetNumSteps(mem, &ns); IDAGetNumResEvals(mem, &nre); IDAGetNumJacEvals(mem, &nje);
    IDAGetNumErrTestFails(mem, &nef); IDAGetNumNonlinSolvIters(mem, &nni); IDAGetNumNonlinSolvConvFails(mem, &nnf);
    x_end = NV_Ith_S(yy, ix);
    IDAFree(&mem); SUNLinSolFree(LS); SUNMatDestroy(A);
    N_VDestroy(yy); N_VDestroy(yp); N_VDestroy(av); N_VDestroy(id);
  }
  printf("{\"nsteps\": %ld, \"nres\": %ld, \"njac\": %ld, \"netfails\": %ld, \"nniters\": %ld, \"nncfails\": %ld, "
         "\"cpu_s\": %.6f, \"state_end\": %.15e}\n", ns, nre, nje, nef, nni, nnf, best, x_end);
  SUNContext_Free(&ctx);
  return 0;
}
