/* fmu.c -- FMI 2.0 wrapper (Model Exchange and Co-Simulation) around the CasADi-generated EHSA
 * functions and the numerical core of ehsa_core.c (ehsa project, issue 13).
 *
 * Value references (see modelDescription.xml): the registry parameters 0..NP-1, the Co-Simulation
 * substep EHSA_VR_HMAX, the initial set point EHSA_VR_XSET0, the set-point sine from EHSA_VR_SINE, the inputs from EHSA_VR_IN, the outputs from EHSA_VR_OUT, the continuous states
 * (physical units) from EHSA_VR_X and their derivatives from EHSA_VR_DX.
 *
 * Initialisation: at fmi2ExitInitializationMode the state is set to the equilibrium at the set point
 * x_set_init (a parameter, default 0), SCAS on and the current external force, for the current parameters (Newton on the steady residual from the stored equilibrium, with a parameter
 * continuation when the direct iteration fails).  Co-Simulation: fmi2DoStep integrates with the
 * 2-stage Radau IIA method in substeps of at most cs_substep, the inputs held over the step. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_api.h"
#include "ehsa_core.h"

enum { M_INSTANTIATED, M_INIT, M_EVENT, M_CONT, M_STEP, M_TERMINATED, M_ERROR };

typedef struct {
    ehsa_core core;
    double h_max;
    double x_set_init;        /* set point of the initial equilibrium [m] */
    fmi2Type type;
    int mode;
    int eq_done;              /* the equilibrium for the current inputs/parameters is solved */
    int cache_ok;             /* z, outputs and derivatives are current */
    double y[EHSA_NY];
    double xdot[EHSA_NX];
    char name[128];
    fmi2CallbackFunctions cb;
    int logging;
    long n_bad_trials;        /* ME: trial states without derivatives (NaN returned) */
} Inst;

static void logmsg(Inst *m, fmi2Status st, const char *cat, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!m->cb.logger) return;
    if (st == fmi2OK && !m->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    m->cb.logger(m->cb.componentEnvironment, m->name, st, cat, "%s", buf);
}

static int update(Inst *m) {
    if (m->cache_ok) return 0;
    if (ehsa_outputs(&m->core, m->y) || ehsa_rates(&m->core, m->xdot)) {
        logmsg(m, fmi2Error, "logStatusError", "t = %g s: the algebraic flow balance has no solution "
               "(Newton failed) or a value is not finite", m->core.t);
        return 1;
    }
    m->cache_ok = 1;
    return 0;
}

static int solve_equilibrium(Inst *m) {
    double u_eq[EHSA_NU];
    int i;
    for (i = 0; i < EHSA_NU; ++i) u_eq[i] = m->core.u[i];
    u_eq[0] = m->x_set_init;     /* the set point of the parameter x_set_init */
    u_eq[1] = 1.0;               /* SCAS on (valves open) */
    u_eq[3] = 0.0;               /* at rest: no set-point sine */
    if (m->eq_done) return 0;
    if (ehsa_equilibrium(&m->core, u_eq)) {
        logmsg(m, fmi2Error, "logStatusError", "no equilibrium found for the given parameters and inputs "
               "(Newton with parameter continuation from the stored equilibrium failed)");
        return 1;
    }
    m->eq_done = 1;
    m->cache_ok = 0;
    return 0;
}

/* ---------------------------------------------------------------------------------------------------- */
FMI2_EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
FMI2_EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

FMI2_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    if (!c) return fmi2Error;
    ((Inst *)c)->logging = on;
    return fmi2OK;
}

static void reset_inst(Inst *m) {
    ehsa_core_init(&m->core);
    m->h_max = EHSA_H_MAX_DEFAULT;
    m->x_set_init = 0.0;
    m->mode = M_INSTANTIATED;
    m->eq_done = 0;
    m->cache_ok = 0;
}

FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                                          const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Inst *m;
    (void)location; (void)visible;
    if (!cb) return NULL;
    if (!guid || strcmp(guid, EHSA_GUID) != 0) {
        if (cb->logger) cb->logger(cb->componentEnvironment, name ? name : "ehsa", fmi2Error, "logStatusError",
                                   "wrong guid %s, expected %s", guid ? guid : "(null)", EHSA_GUID);
        return NULL;
    }
    m = cb->allocateMemory ? (Inst *)cb->allocateMemory(1, sizeof(Inst)) : (Inst *)calloc(1, sizeof(Inst));
    if (!m) return NULL;
    m->cb = *cb;
    m->type = type;
    m->logging = logging;
    snprintf(m->name, sizeof(m->name), "%s", name ? name : "ehsa");
    reset_inst(m);
    return (fmi2Component)m;
}

FMI2_EXPORT void fmi2FreeInstance(fmi2Component c) {
    Inst *m = (Inst *)c;
    if (!m) return;
    if (m->cb.freeMemory) m->cb.freeMemory(m);
    else free(m);
}

FMI2_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_def, fmi2Real tol, fmi2Real t0,
                                           fmi2Boolean stop_def, fmi2Real t_stop) {
    Inst *m = (Inst *)c;
    (void)tol_def; (void)tol; (void)stop_def; (void)t_stop;
    if (!m) return fmi2Error;
    m->core.t = t0;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Inst *m = (Inst *)c;
    if (!m) return fmi2Error;
    m->mode = M_INIT;
    m->eq_done = 0;
    m->cache_ok = 0;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *m = (Inst *)c;
    if (!m) return fmi2Error;
    if (solve_equilibrium(m) || update(m)) { m->mode = M_ERROR; return fmi2Error; }
    m->mode = m->type == fmi2ModelExchange ? M_EVENT : M_STEP;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2Terminate(fmi2Component c) {
    if (!c) return fmi2Error;
    ((Inst *)c)->mode = M_TERMINATED;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    if (!c) return fmi2Error;
    reset_inst((Inst *)c);
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *m = (Inst *)c;
    size_t i;
    if (!m) return fmi2Error;
    if (n == 0) return fmi2OK;
    for (i = 0; i < n; ++i) {
        unsigned r = vr[i];
        if (r < EHSA_NP) { v[i] = m->core.p[r]; continue; }
        if (r == EHSA_VR_HMAX) { v[i] = m->h_max; continue; }
        if (r == EHSA_VR_XSET0) { v[i] = m->x_set_init; continue; }
        if (r >= EHSA_VR_SINE && r < EHSA_VR_SINE + EHSA_NU - EHSA_NU_IN) {
            v[i] = m->core.u[EHSA_NU_IN + r - EHSA_VR_SINE]; continue;
        }
        if (r >= EHSA_VR_IN && r < EHSA_VR_IN + EHSA_NU_IN) { v[i] = m->core.u[r - EHSA_VR_IN]; continue; }
        if (r >= EHSA_VR_OUT && r < EHSA_VR_DX + EHSA_NX) {
            if (m->mode == M_INIT && solve_equilibrium(m)) return fmi2Error;
            if (update(m)) return fmi2Error;
            if (r < EHSA_VR_X) v[i] = m->y[r - EHSA_VR_OUT];
            else if (r < EHSA_VR_DX) v[i] = m->core.x[r - EHSA_VR_X] * ehsa_x_scale[r - EHSA_VR_X];
            else v[i] = m->xdot[r - EHSA_VR_DX] * ehsa_x_scale[r - EHSA_VR_DX];
            continue;
        }
        logmsg(m, fmi2Error, "logStatusError", "fmi2GetReal: unknown value reference %u", r);
        return fmi2Error;
    }
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Inst *m = (Inst *)c;
    size_t i;
    if (!m) return fmi2Error;
    for (i = 0; i < n; ++i) {
        unsigned r = vr[i];
        if (!isfinite(v[i])) {
            logmsg(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u: %g is not finite", r, v[i]);
            return fmi2Error;
        }
        if (r < EHSA_NP) {
            if (v[i] < ehsa_p_min[r] || v[i] > ehsa_p_max[r]) {
                logmsg(m, fmi2Error, "logStatusError", "parameter %s = %g is outside the valid range [%g, %g]",
                       ehsa_param_names[r], v[i], ehsa_p_min[r], ehsa_p_max[r]);
                return fmi2Error;
            }
            m->core.p[r] = v[i];
            if (m->mode == M_INSTANTIATED || m->mode == M_INIT) m->eq_done = 0;
        } else if (r == EHSA_VR_HMAX) {
            if (!(v[i] > 0.0 && v[i] <= 1.0)) {
                logmsg(m, fmi2Error, "logStatusError", "cs_substep = %g s is outside the valid range (0, 1] s", v[i]);
                return fmi2Error;
            }
            m->h_max = v[i];
        } else if (r == EHSA_VR_XSET0) {
            if (!(fabs(v[i]) <= 0.1)) {
                logmsg(m, fmi2Error, "logStatusError", "x_set_init = %g m is outside the valid range [-0.1, 0.1] m", v[i]);
                return fmi2Error;
            }
            m->x_set_init = v[i];
            if (m->mode == M_INSTANTIATED || m->mode == M_INIT) m->eq_done = 0;
        } else if ((r >= EHSA_VR_IN && r < EHSA_VR_IN + EHSA_NU_IN)
                   || (r >= EHSA_VR_SINE && r < EHSA_VR_SINE + EHSA_NU - EHSA_NU_IN)) {
            int k = r >= EHSA_VR_IN ? (int)(r - EHSA_VR_IN) : EHSA_NU_IN + (int)(r - EHSA_VR_SINE);
            if (v[i] < ehsa_u_min[k] || v[i] > ehsa_u_max[k]) {
                logmsg(m, fmi2Error, "logStatusError", "%s = %g is outside the valid range [%g, %g]",
                       ehsa_input_names[k], v[i], ehsa_u_min[k], ehsa_u_max[k]);
                return fmi2Error;
            }
            m->core.u[k] = v[i];
            if (m->mode == M_INSTANTIATED || m->mode == M_INIT) m->eq_done = 0;
        } else {
            logmsg(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u cannot be set", r);
            return fmi2Error;
        }
    }
    m->cache_ok = 0;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)vr; (void)v;
    return (c && n == 0) ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)vr; (void)v;
    return (c && n == 0) ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)vr; (void)v;
    return (c && n == 0) ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)vr; (void)v;
    return (c && n == 0) ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)vr; (void)v;
    return (c && n == 0) ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)vr; (void)v;
    return (c && n == 0) ? fmi2OK : fmi2Error;
}

/* FMU state handling and directional derivatives are not provided (capability flags false) */
FMI2_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
FMI2_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
FMI2_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
FMI2_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n; return fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s; return fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                                    const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                                    fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}

/* ---- Model Exchange ----------------------------------------------------------------------------------- */
FMI2_EXPORT fmi2Status fmi2EnterEventMode(fmi2Component c) {
    if (!c) return fmi2Error;
    ((Inst *)c)->mode = M_EVENT;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) {
    if (!c || !e) return fmi2Error;
    e->newDiscreteStatesNeeded = fmi2False;
    e->terminateSimulation = fmi2False;
    e->nominalsOfContinuousStatesChanged = fmi2False;
    e->valuesOfContinuousStatesChanged = fmi2False;
    e->nextEventTimeDefined = fmi2False;
    e->nextEventTime = 0.0;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    if (!c) return fmi2Error;
    ((Inst *)c)->mode = M_CONT;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_set_prior, fmi2Boolean *enter_event,
                                                   fmi2Boolean *terminate) {
    (void)no_set_prior;
    if (!c) return fmi2Error;
    if (enter_event) *enter_event = fmi2False;
    if (terminate) *terminate = fmi2False;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
    Inst *m = (Inst *)c;
    if (!m) return fmi2Error;
    m->core.t = t;
    m->cache_ok = 0;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    Inst *m = (Inst *)c;
    size_t i;
    if (!m || n != EHSA_NX) return fmi2Error;
    for (i = 0; i < n; ++i) m->core.x[i] = x[i] / ehsa_x_scale[i];
    m->cache_ok = 0;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    Inst *m = (Inst *)c;
    size_t i;
    if (!m || n != EHSA_NX) return fmi2Error;
    if (ehsa_rates(&m->core, m->xdot)) {
        /* a trial state of the importer's integrator where the flow balance has no solution or the model is
         * not finite (e.g. a chamber pressure far below zero): NaN derivatives with a warning, so that the
         * integrator rejects the trial and retries with a shorter step; the state itself is untouched */
        m->n_bad_trials++;
        if (m->n_bad_trials <= 3)
            logmsg(m, fmi2Warning, "logStatusWarning", "t = %g s: no derivatives at this trial state (the "
                   "algebraic flow balance has no solution or a value is not finite); returned NaN", m->core.t);
        for (i = 0; i < n; ++i) dx[i] = NAN;
        m->cache_ok = 0;
        return fmi2Warning;
    }
    for (i = 0; i < n; ++i) dx[i] = m->xdot[i] * ehsa_x_scale[i];
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real ev[], size_t n) {
    (void)ev;
    return (c && n == 0) ? fmi2OK : fmi2Error;
}

FMI2_EXPORT fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    Inst *m = (Inst *)c;
    size_t i;
    if (!m || n != EHSA_NX) return fmi2Error;
    for (i = 0; i < n; ++i) x[i] = m->core.x[i] * ehsa_x_scale[i];
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    size_t i;
    if (!c || n != EHSA_NX) return fmi2Error;
    for (i = 0; i < n; ++i) x[i] = ehsa_x_scale[i];
    return fmi2OK;
}

/* ---- Co-Simulation ------------------------------------------------------------------------------------ */
FMI2_EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                   const fmi2Integer order[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                    const fmi2Integer order[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
}

FMI2_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real H, fmi2Boolean no_set_prior) {
    Inst *m = (Inst *)c;
    (void)no_set_prior;
    if (!m) return fmi2Error;
    if (m->mode != M_STEP) {
        logmsg(m, fmi2Error, "logStatusError", "fmi2DoStep called outside step mode");
        return fmi2Error;
    }
    if (!(H > 0.0)) {
        logmsg(m, fmi2Error, "logStatusError", "fmi2DoStep: communication step %g s is not positive", H);
        return fmi2Error;
    }
    if (fabs(t - m->core.t) > 1e-9 * (1.0 + fabs(t))) {
        logmsg(m, fmi2Error, "logStatusError", "fmi2DoStep: t = %.12g s differs from the FMU time %.12g s",
               t, m->core.t);
        return fmi2Error;
    }
    m->core.t = t;
    if (ehsa_advance(&m->core, H, m->h_max)) {
        logmsg(m, fmi2Error, "logStatusError", "fmi2DoStep: the Radau IIA Newton iteration failed at t = %.9g s "
               "even at step %g s", m->core.t, m->h_max / 4096.0);
        m->mode = M_ERROR;
        return fmi2Error;
    }
    m->core.t = t + H;
    m->cache_ok = 0;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
FMI2_EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
FMI2_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    Inst *m = (Inst *)c;
    if (!m || k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = m->core.t;
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
FMI2_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    Inst *m = (Inst *)c;
    if (!m || k != fmi2Terminated) return fmi2Discard;
    *v = fmi2False;
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
