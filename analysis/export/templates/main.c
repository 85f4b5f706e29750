/* main.c -- fixed-step implicit loop of the EHSA model: a set-point step from the stored equilibrium
 * (ehsa project, issue 13).  Usage: ./ehsa_step [h_s] [t_end_s] [x_step_m] [every]
 * Writes "t,<outputs>" CSV on stdout every `every` steps; the CPU cost per step on stderr (the loop's
 * CPU time over the steps, output rows included: give every = number of steps for the bare step cost).
 * Every step is one 2-stage Radau IIA step of length h (no step-size control: a real-time loop). */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "ehsa_core.h"

static ehsa_core core;     /* static: the Newton work arrays are large for a stack */

static void print_row(ehsa_core *c, const double *y) {
    int k;
    printf("%.9g", c->t);
    for (k = 0; k < EHSA_NY; ++k) printf(",%.9g", y[k]);
    printf("\n");
}

int main(int argc, char **argv) {
    double h = argc > 1 ? atof(argv[1]) : 2e-5;
    double t_end = argc > 2 ? atof(argv[2]) : 0.1;
    double x_step = argc > 3 ? atof(argv[3]) : 1.5e-3;
    long every = argc > 4 ? atol(argv[4]) : 5;
    double y[EHSA_NY];
    long n, k;
    int j;
    clock_t c0;
    double cpu;

    if (!(h > 0.0) || !(t_end > 0.0) || every < 1) {
        fprintf(stderr, "usage: %s [h_s > 0] [t_end_s > 0] [x_step_m] [every >= 1]\n", argv[0]);
        return 2;
    }
    ehsa_core_init(&core);                 /* the stored equilibrium at x_set = 0 */
    n = (long)(t_end / h + 0.5);
    printf("t");
    for (j = 0; j < EHSA_NY; ++j) printf(",%s", ehsa_output_names[j]);
    printf("\n");
    if (ehsa_outputs(&core, y)) { fprintf(stderr, "outputs failed at t = 0\n"); return 1; }
    print_row(&core, y);
    core.u[0] = x_step;                    /* the set-point step at t = 0 */
    c0 = clock();
    for (k = 1; k <= n; ++k) {
        if (ehsa_step(&core, h)) {
            fprintf(stderr, "step %ld (t = %.9g s): the Newton iteration did not converge at h = %g s\n",
                    k, core.t, h);
            return 1;
        }
        if (k % every == 0 || k == n) {
            if (ehsa_outputs(&core, y)) { fprintf(stderr, "outputs failed at t = %g\n", core.t); return 1; }
            print_row(&core, y);
        }
    }
    cpu = (double)(clock() - c0) / CLOCKS_PER_SEC;
    fprintf(stderr, "steps %ld  h %g s  cpu %.6g s  cpu_per_step_us %.4g  newton_iters %ld\n",
            n, h, cpu, 1e6 * cpu / n, core.n_newton);
    return 0;
}
