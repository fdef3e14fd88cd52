/* Two small third-party-style FMI 2.0 Model Exchange FMUs for tests/cosim/test_me.py, one source:
 *   -DBALL: a bouncing ball, h' = v, v' = -g; a state event (indicator h) at the floor sets
 *           v = -e v; after max_bounces bounces (0: never) it asks to terminate the simulation.
 *   -DOSC:  a linear oscillator with a held force, x' = v, v' = F - w^2 x; a time event at
 *           t_kick adds kick to v (the next event time is announced by fmi2NewDiscreteStates).
 * Model Exchange only; no global state.  Compiled by the test against fmpy's FMI 2.0 headers.
 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#if defined(BALL)
enum { H, V, DER_H, DER_V, G, E, H0, NR };
enum { MAX_BOUNCES, BOUNCES, NI };
#define NX 2
#define NZ 1
#define GUID "{me-test-ball}"
#elif defined(OSC)
enum { X, V, DER_X, DER_V, W, F, T_KICK, KICK, X0, V0, NR };
enum { NI = 1 };
#define NX 2
#define NZ 0
#define GUID "{me-test-osc}"
#else
#error "define BALL or OSC"
#endif

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    double time;
    double r[NR];
    int i[NI];
    int mode; /* 0 instantiated, 1 initialization, 2 event, 3 continuous, 4 terminated */
    int kicked;
} Model;

static void logmsg(Model *m, fmi2Status s, const char *msg) {
    if (m->cb.logger) m->cb.logger(m->cb.componentEnvironment, m->name, s, "logStatusError", "%s", msg);
}

static void derivatives(Model *m) {
#if defined(BALL)
    m->r[DER_H] = m->r[V];
    m->r[DER_V] = -m->r[G];
#else
    m->r[DER_X] = m->r[V];
    m->r[DER_V] = m->r[F] - m->r[W] * m->r[W] * m->r[X];
#endif
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    (void)res; (void)vis; (void)log;
    if (type != fmi2ModelExchange || strcmp(guid, GUID) != 0) return NULL;
    Model *m = cb->allocateMemory(1, sizeof(Model));
    if (!m) return NULL;
    m->cb = *cb;
    snprintf(m->name, sizeof m->name, "%s", name);
#if defined(BALL)
    m->r[G] = 9.81; m->r[E] = 0.7; m->r[H0] = 1.0; m->i[MAX_BOUNCES] = 0;
#else
    m->r[W] = 2.0; m->r[T_KICK] = 0.25; m->r[KICK] = 1.0; m->r[X0] = 1.0; m->r[V0] = 0.0;
#endif
    return m;
}

void fmi2FreeInstance(fmi2Component c) { Model *m = c; if (m) m->cb.freeMemory(m); }
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK;
}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean sd, fmi2Real stop) {
    (void)td; (void)tol; (void)sd; (void)stop;
    ((Model *)c)->time = t0; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { ((Model *)c)->mode = 1; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = c;
#if defined(BALL)
    if (!(m->r[G] > 0)) { logmsg(m, fmi2Error, "g must be > 0"); return fmi2Error; }
    m->r[H] = m->r[H0]; m->r[V] = 0.0; m->i[BOUNCES] = 0;
#else
    if (!(m->r[W] > 0)) { logmsg(m, fmi2Error, "w must be > 0"); return fmi2Error; }
    m->r[X] = m->r[X0]; m->r[V] = m->r[V0]; m->kicked = m->time >= m->r[T_KICK] + 1e-12;
#endif
    derivatives(m);
    m->mode = 2;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { ((Model *)c)->mode = 4; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Model *m = c;
    derivatives(m);
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NR) return fmi2Error; v[k] = m->r[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NR) return fmi2Error; m->r[vr[k]] = v[k]; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NI) return fmi2Error; v[k] = m->i[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NI) return fmi2Error; m->i[vr[k]] = v[k]; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n; return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s; return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}

/* ---- Model Exchange ---- */
fmi2Status fmi2EnterEventMode(fmi2Component c) { ((Model *)c)->mode = 2; return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *ev) {
    Model *m = c;
    ev->newDiscreteStatesNeeded = fmi2False;
    ev->terminateSimulation = fmi2False;
    ev->nominalsOfContinuousStatesChanged = fmi2False;
    ev->valuesOfContinuousStatesChanged = fmi2False;
    ev->nextEventTimeDefined = fmi2False;
    ev->nextEventTime = 0.0;
#if defined(BALL)
    if (m->r[H] <= 0.0 && m->r[V] < 0.0) {
        m->r[H] = DBL_MIN;
        m->r[V] = -m->r[E] * m->r[V];
        m->i[BOUNCES] += 1;
        ev->valuesOfContinuousStatesChanged = fmi2True;
        if (m->i[MAX_BOUNCES] > 0 && m->i[BOUNCES] >= m->i[MAX_BOUNCES])
            ev->terminateSimulation = fmi2True;
    }
#else
    if (!m->kicked && m->time >= m->r[T_KICK] - 1e-12) {
        m->kicked = 1;
        m->r[V] += m->r[KICK];
        ev->valuesOfContinuousStatesChanged = fmi2True;
    }
    if (!m->kicked) { ev->nextEventTimeDefined = fmi2True; ev->nextEventTime = m->r[T_KICK]; }
#endif
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { ((Model *)c)->mode = 3; return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noset, fmi2Boolean *enter,
                                       fmi2Boolean *term) {
    (void)c; (void)noset; *enter = fmi2False; *term = fmi2False; return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Model *)c)->time = t; return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    Model *m = c;
    if (nx != NX) return fmi2Error;
    m->r[0] = x[0]; m->r[1] = x[1];
    return fmi2OK;
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Model *m = c;
    if (nx != NX) return fmi2Error;
    derivatives(m);
    dx[0] = m->r[2]; dx[1] = m->r[3];
    return fmi2OK;
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    Model *m = c;
    if (nz != NZ) return fmi2Error;
#if defined(BALL)
    z[0] = m->r[H];
#else
    (void)m; (void)z;
#endif
    return fmi2OK;
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Model *m = c;
    if (nx != NX) return fmi2Error;
    x[0] = m->r[0]; x[1] = m->r[1];
    return fmi2OK;
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)c;
    for (size_t k = 0; k < nx; k++) x[k] = 1.0;
    return fmi2OK;
}
