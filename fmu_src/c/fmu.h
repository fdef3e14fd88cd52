/* The contract between the shared FMI 2.0 layer (fmi2.c) and one model's files.
 *
 * Every C FMU is fmi2.c + its model's files (plant.c, trajectory.c, environment.c, sensor.c,
 * adaptive.c; the supervisor is cut like its numpy core: supervisor.c, costs.c, refine.c,
 * boxmin.c, bank.c with supervisor_internal.h) + what that model needs (random.c) + the
 * generated variables.h of its model (value references, types, causalities and start values
 * from auvcosim/model/variables.py) and the generated checks.c (its parameter checks, from
 * auvcosim/model/rules.py); neither is written by hand.  The layer owns the FMI surface:
 * argument and state-machine checks,
 * get/set by value reference, logging, FMU state, Model Exchange bookkeeping.  The model file
 * owns the equations and its own state.  There is no global mutable state anywhere: everything
 * lives in an Instance, so many instances run in one process.
 */
#ifndef AUVCOSIM_FMU_H
#define AUVCOSIM_FMU_H

#include <stddef.h>
#include "fmi2Functions.h"

typedef enum { VAR_REAL = 0, VAR_INTEGER = 1, VAR_STRING = 2 } VarType;
typedef enum { VAR_INPUT = 0, VAR_OUTPUT = 1, VAR_PARAMETER = 2 } VarCausality;

/* One scalar variable; variables.h defines `static const VarInfo MODEL_VARS[N_VARS]`, indexed
 * by value reference (value reference = position in the Interface of variables.py). */
typedef struct {
    const char *name;
    VarType type;
    VarCausality causality;
    double start_real;        /* VAR_REAL */
    int start_integer;        /* VAR_INTEGER */
    const char *start_string; /* VAR_STRING */
} VarInfo;

/* The generated table of this model (macros N_VARS, N_STATES, VR_<name>, ... and MODEL_VARS);
 * it includes this file itself, so either header may come first. */
#include "variables.h"

typedef enum {
    PHASE_INSTANTIATED,
    PHASE_INITIALIZATION,
    PHASE_STEP /* CS stepping or ME event mode */,
    PHASE_CONTINUOUS /* ME continuous-time mode */,
    PHASE_TERMINATED,
    PHASE_ERROR
} Phase;

/* What the layer keeps for every instance.  Values live by value reference: real[vr] for a
 * Real, integer[vr] for an Integer, string[vr] for a String (a heap copy); the other slots of
 * a vr are unused.  The model reads parameters and inputs and writes outputs there. */
typedef struct Instance {
    char *instance_name;
    fmi2Type type;            /* fmi2CoSimulation or fmi2ModelExchange */
    fmi2CallbackFunctions cb; /* a copy of the host's callbacks */
    fmi2Boolean logging_on;
    Phase phase;
    double time; /* CS: current communication point; ME: fmi2SetTime */
    double start_time, stop_time;
    int stop_time_defined;
    double real[N_VARS];
    int integer[N_VARS];
    char *string[N_VARS];
    void *model; /* the model's own state (model_new) */
} Instance;

/* ---- provided by the layer (fmi2.c), for the model file ---------------------------------- */

/* Log through the host's logger (always for fmi2Error/Discard/Fatal, else if logging is on).
 * Messages that concern a variable name it, e.g. "h_int = -1 must be > 0". */
void fmu_log(Instance *c, fmi2Status status, const char *fmt, ...);
/* The host's allocateMemory (zeroed) / freeMemory. */
void *fmu_calloc(Instance *c, size_t n, size_t size);
void fmu_free(Instance *c, void *p);
/* Copy of the string s, with the host's allocator (NULL if out of memory). */
char *fmu_strdup(Instance *c, const char *s);

/* v as Python's repr(v) writes it, into buf (at least 32 chars), so that a C FMU's message
 * reads word for word like the numpy core's. */
const char *fmu_repr(char *buf, double v);

/* ---- generated (checks.c, from auvcosim/model/rules.py) ---------------------------------- */

/* Check the parameters r (Reals), in (Integers), s (Strings), indexed by value reference, by
 * the model's rules in their order: 1 if all hold; else 0, with the numpy core's message of
 * the first violated rule logged as fmi2Error (values as fmu_repr writes them).  A model calls
 * it first thing in its configuration, with c->real, c->integer, c->string or the copies of
 * an FMU state; there are no hand-written parameter checks. */
int model_check_parameters(Instance *c, const double *r, const int *in, char *const *s);

/* ---- provided by the model file ---------------------------------------------------------- */

/* At fmi2Instantiate, after the layer set every variable to its start value: allocate the
 * model's state (fmu_calloc) and return it, or NULL if out of memory. */
void *model_new(Instance *c);
/* At fmi2FreeInstance: free everything model_new and later calls allocated. */
void model_free(Instance *c);
/* At fmi2ExitInitializationMode: check every parameter (model_check_parameters; a bad one:
 * return fmi2Error, never fmi2Fatal), set up the state from the parameters at c->time and
 * compute the outputs. */
fmi2Status model_exit_initialization(Instance *c);
/* Co-Simulation fmi2DoStep from c->time to c->time + h (the layer has checked h > 0, the
 * communication point, the stop time and finiteness of the inputs); the layer advances
 * c->time after fmi2OK.  fmi2Discard (with a log message) refuses the step, leaving the
 * state as it was. */
fmi2Status model_do_step(Instance *c, double h);
/* Outputs from the current state, inputs and c->time (ME: at every fmi2Get* after a change;
 * CS feedthrough models: after an input changed between steps). */
void model_outputs(Instance *c);
/* FMU state: a flat copy of the model's state (any pointers it holds are re-created on load).
 * The layer saves time, phase and the variable values itself.  model_state_load checks the
 * model part before it changes anything: every flag, index, count and size in range and
 * consistent with the state's configuration (stepping: the state's phase is one after
 * fmi2ExitInitializationMode, so the model must be configured); otherwise fmi2Error with a
 * message naming the model, the instance unchanged. */
size_t model_state_size(const Instance *c);
void model_state_save(const Instance *c, unsigned char *buf);
fmi2Status model_state_load(Instance *c, const unsigned char *buf, size_t size, int stepping);

#if N_STATES > 0 || defined(MODEL_EXCHANGE)
/* Model Exchange: continuous states x (and their derivatives), in a fixed order that
 * variables.h documents; time events through model_next_event_time (return a negative
 * number for none) and model_event_update at that time. */
void model_get_states(const Instance *c, double *x);
void model_set_states(Instance *c, const double *x);
void model_derivatives(Instance *c, double *dx);
double model_next_event_time(const Instance *c);
void model_event_update(Instance *c);
#endif

#endif
