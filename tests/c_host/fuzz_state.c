/* Fuzzes the model part of a C FMU's serialized state (tests/test_faults.py).
 *
 * usage: fuzz_state LIBRARY GUID RESOURCES N_STRINGS [r:VR=value | i:VR=value ...]
 *
 * One Co-Simulation instance; three base states: instantiated, in initialization mode (the
 * parameters set) and stepping (after fmi2ExitInitializationMode and three steps of 0.01 s).
 * For each, every 4-byte aligned field of the model part (the end of the state, after the
 * layer's header, values and N_STRINGS strings) is replaced in turn by 0, -1 and INT32_MAX,
 * and every 8-byte aligned one by INT64_MAX, NaN, +Inf, -Inf and 1e308; the state is
 * deserialized and set, the outputs are read and one step is taken; then the base state is
 * set again (that must succeed).  The unconfigured base states are also set with the
 * layer's phase patched to stepping, and stepped if accepted.  Prints the number of trials,
 * of refused states and of patched never-configured states accepted; exit 0, or 2..4 on a
 * harness failure.  Memory errors and undefined behaviour are the
 * sanitizers' to report. */
#include <dlfcn.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String msg, ...)
{
    (void)e, (void)n, (void)s, (void)c, (void)msg;
}

#define F(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name)

/* where the model part begins in a serialized state (the layer's format, fmi2.c) */
static size_t model_offset(const fmi2Byte *b, size_t size, int n_strings)
{
    uint32_t nvars, glen;
    uint64_t n;
    size_t at;
    memcpy(&nvars, b + 16, 4);
    memcpy(&glen, b + 20, 4);
    at = 24 + glen + 3 * 8 + 4 * 4 + 8 + (size_t)nvars * 8 + (size_t)nvars * 4;
    for (int i = 0; i < n_strings && at + 8 <= size; i++) {
        memcpy(&n, b + at, 8);
        at += 8 + (size_t)n;
    }
    return at + 8; /* the model part's size, then the model part */
}

int main(int argc, char **argv)
{
    void *lib = dlopen(argv[1], RTLD_NOW);
    if (!lib) {
        fprintf(stderr, "%s\n", dlerror());
        return 2;
    }
    F(Instantiate); F(SetupExperiment); F(EnterInitializationMode); F(ExitInitializationMode);
    F(SetReal); F(SetInteger); F(GetReal); F(DoStep); F(GetFMUstate); F(SetFMUstate);
    F(SerializedFMUstateSize); F(SerializeFMUstate); F(DeSerializeFMUstate);
    F(FreeFMUstate); F(FreeInstance);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("fuzz", fmi2CoSimulation, argv[2], argv[3], &cb, 0, 0);
    int n_strings = atoi(argv[4]);
    fmi2FMUstate base[3] = {NULL, NULL, NULL};
    double t_base[3] = {0.0, 0.0, 0.03};
    if (c == NULL)
        return 2;
    SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    GetFMUstate(c, &base[0]);
    EnterInitializationMode(c);
    for (int k = 5; k < argc; k++) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[k] + 2);
        const char *v = strchr(argv[k], '=') + 1;
        if (argv[k][0] == 'r') {
            fmi2Real x = atof(v);
            SetReal(c, &vr, 1, &x);
        } else {
            fmi2Integer x = atoi(v);
            SetInteger(c, &vr, 1, &x);
        }
    }
    GetFMUstate(c, &base[1]);
    if (ExitInitializationMode(c) != fmi2OK)
        return 3;
    for (int k = 0; k < 3; k++)
        if (DoStep(c, k * 0.01, 0.01, fmi2True) != fmi2OK)
            return 3;
    GetFMUstate(c, &base[2]);
    static const int32_t i32[] = {0, -1, INT32_MAX};
    long trials = 0, refused = 0, accepted = 0;
    for (int b = 0; b < 3; b++) {
        size_t size;
        SerializedFMUstateSize(c, base[b], &size);
        fmi2Byte *blob = malloc(size), *work = malloc(size);
        SerializeFMUstate(c, base[b], blob, size);
        size_t mo = model_offset(blob, size, n_strings);
        if (mo > size)
            return 4;
        for (int32_t phase = 2; b < 2 && phase <= 3; phase++) { /* step, continuous-time */
            uint32_t glen;
            fmi2FMUstate s = NULL;
            memcpy(&glen, blob + 20, 4);
            memcpy(work, blob, size);
            memcpy(work + 24 + glen + 3 * 8 + 4, &phase, 4);
            if (DeSerializeFMUstate(c, work, size, &s) == fmi2OK) {
                if (SetFMUstate(c, s) == fmi2OK) {
                    accepted += b == 0; /* instantiated: never configured */
                    DoStep(c, 0.0, 0.01, fmi2True);
                }
                FreeFMUstate(c, &s);
                if (SetFMUstate(c, base[b]) != fmi2OK)
                    return 4;
            }
        }
        for (size_t off = 0; off + 4 <= size - mo; off += 4)
            for (int v = 0; v < 8; v++) {
                if (v < 3) {
                    memcpy(work, blob, size);
                    memcpy(work + mo + off, &i32[v], 4);
                } else {
                    const double d[] = {NAN, INFINITY, -INFINITY, 1e308};
                    const int64_t big = INT64_MAX;
                    if (off % 8 || off + 8 > size - mo)
                        continue;
                    memcpy(work, blob, size);
                    if (v == 3)
                        memcpy(work + mo + off, &big, 8);
                    else
                        memcpy(work + mo + off, &d[v - 4], 8);
                }
                fmi2FMUstate s = NULL;
                double y[64];
                fmi2ValueReference vrs[64];
                trials++;
                if (DeSerializeFMUstate(c, work, size, &s) != fmi2OK) {
                    refused++;
                    continue;
                }
                if (SetFMUstate(c, s) != fmi2OK) {
                    refused++;
                } else {
                    for (int k = 0; k < 64; k++)
                        vrs[k] = (fmi2ValueReference)k;
                    for (int k = 0; k < 64; k++)
                        GetReal(c, &vrs[k], 1, &y[k]); /* not every vr is a Real: refused */
                    DoStep(c, t_base[b], 0.01, fmi2True);
                }
                FreeFMUstate(c, &s);
                if (SetFMUstate(c, base[b]) != fmi2OK)
                    return 4;
            }
        free(blob);
        free(work);
    }
    printf("%ld %ld %ld\n", trials, refused, accepted);
    for (int b = 0; b < 3; b++)
        FreeFMUstate(c, &base[b]);
    FreeInstance(c);
    dlclose(lib);
    return 0;
}
