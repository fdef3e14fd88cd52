/* A minimal FMI 2.0 co-simulation FMU that misbehaves on purpose (for tests/cosim/test_faults.py).
 *
 * Variables (value references): y (0, Real output) = the time, fault_time (1, Real parameter),
 * fault (2, Integer parameter; its start value, 1 in an FMU whose guid names "Segfault", 2
 * "Abort", 3 "Loop", 4 "CrashInInstantiate", 5 "CrashInEnter", 6 "CrashInExit", 7 "HangInExit",
 * else 0). The first doStep that ends after fault_time does what `fault` says: 0 nothing,
 * 1 write through a null pointer (SIGSEGV), 2 abort() (SIGABRT), 3 loop for ever. Faults 4 to 7
 * strike before the first step: 4 a SIGSEGV in fmi2Instantiate, 5 in
 * fmi2EnterInitializationMode, 6 in fmi2ExitInitializationMode, 7 a loop for ever in
 * fmi2ExitInitializationMode. Two statuses: 8 makes that doStep return fmi2Error, and with 9
 * fmi2GetReal returns fmi2Discard once the time is past fault_time. Written for this project
 * from the FMI 2.0 standard's function signatures. */
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime,
               fmi2Terminated } fmi2StatusKind;
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                   fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

typedef struct {
    double time, fault_time;
    int fault;
} Instance;

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String resources, const fmi2CallbackFunctions *cb,
                                     fmi2Boolean visible, fmi2Boolean logging) {
    Instance *c = calloc(1, sizeof(Instance));
    if (!c) return NULL;
    c->fault_time = 0.05;
    /* the start value of `fault` in the model description, which names it in the guid */
    if (guid && strstr(guid, "Segfault")) c->fault = 1;
    if (guid && strstr(guid, "Abort")) c->fault = 2;
    if (guid && strstr(guid, "Loop")) c->fault = 3;
    if (guid && strstr(guid, "CrashInInstantiate")) *(volatile int *)0 = 4;
    if (guid && strstr(guid, "CrashInEnter")) c->fault = 5;
    if (guid && strstr(guid, "CrashInExit")) c->fault = 6;
    if (guid && strstr(guid, "HangInExit")) c->fault = 7;
    return c;
}
EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String cats[]) { return fmi2OK; }
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                                      fmi2Real start, fmi2Boolean stop_defined,
                                      fmi2Real stop) {
    ((Instance *)c)->time = start;
    return fmi2OK;
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    if (((Instance *)c)->fault == 5) *(volatile int *)0 = 5;
    return fmi2OK;
}
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    if (((Instance *)c)->fault == 6) *(volatile int *)0 = 6;
    if (((Instance *)c)->fault == 7) {
        volatile int forever = 1;
        while (forever) {
        }
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real value[]) {
    Instance *x = c;
    if (x->fault == 9 && x->time > x->fault_time + 1e-12) return fmi2Discard;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 0) value[i] = x->time;
        else if (vr[i] == 1) value[i] = x->fault_time;
        else return fmi2Error;
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Integer value[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 2) return fmi2Error;
        value[i] = ((Instance *)c)->fault;
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Boolean value[]) { return n ? fmi2Error : fmi2OK; }
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2String value[]) { return n ? fmi2Error : fmi2OK; }
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real value[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 1) return fmi2Error;
        ((Instance *)c)->fault_time = value[i];
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Integer value[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 2) return fmi2Error;
        ((Instance *)c)->fault = value[i];
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Boolean value[]) { return n ? fmi2Error : fmi2OK; }
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                const fmi2String value[]) { return n ? fmi2Error : fmi2OK; }

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { return fmi2Error; }
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return fmi2Error; }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { return fmi2Error; }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    return fmi2Error;
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[],
                                        size_t n) { return fmi2Error; }
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                          fmi2FMUstate *s) { return fmi2Error; }
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                               size_t nu, const fmi2ValueReference z[],
                                               size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    return fmi2Error;
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                              size_t n, const fmi2Integer order[],
                                              const fmi2Real value[]) { return fmi2Error; }
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t n, const fmi2Integer order[],
                                               fmi2Real value[]) { return fmi2Error; }
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s,
                                       fmi2Integer *v) { return fmi2Error; }
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s,
                                       fmi2Boolean *v) { return fmi2Error; }
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s,
                                      fmi2String *v) { return fmi2Error; }

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Instance *x = c;
    if (t + h > x->fault_time + 1e-12) {
        if (x->fault == 1) *(volatile int *)0 = 1;
        if (x->fault == 2) abort();
        if (x->fault == 3) {
            volatile int forever = 1;
            while (forever) {
            }
        }
        if (x->fault == 8) return fmi2Error;
    }
    x->time = t + h;
    return fmi2OK;
}
