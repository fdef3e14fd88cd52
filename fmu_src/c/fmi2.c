/* The shared FMI 2.0 layer (Co-Simulation and Model Exchange) of every auvcosim C FMU.
 *
 * It owns the FMI surface: argument and state-machine checks, get/set by value reference with
 * type and causality checks, logging, FMU state (get/set/serialize with a checked header) and
 * the Model Exchange bookkeeping; the model file (fmu.h) owns the equations.  No global
 * mutable state: everything lives in the instance, so many instances run in one process.
 *
 * Co-Simulation fmi2DoStep refuses with fmi2Discard and a log message: h <= 0 (or not finite),
 * a communication point other than the current time (relative tolerance 1e-9), a step past
 * the stop time of fmi2SetupExperiment, a non-finite Real input.  In Model Exchange a
 * non-finite Real input is refused at fmi2SetReal (fmi2Discard; the value is kept).
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "variables.h"
#include "fmu.h"

#define TIME_TOL 1e-9
#define STATE_MAGIC "AUVCFMU1"

/* The layer's instance: the model-facing Instance first (so an Instance * is a Layer *). */
typedef struct {
    Instance inst;
    int outputs_dirty; /* an input, the time or a state changed since model_outputs */
    int log_all;       /* category logAll on */
    int log_error;     /* category logError on */
    double next_event; /* ME: the time event announced last (< 0: none) */
    int quiet;         /* no log messages (outputs previewed in initialization mode) */
} Layer;

typedef struct {
    size_t size;
    unsigned char data[];
} SavedState;

/* ------------------------------------------------------------------ services for the model */

/* s (one number printf wrote) with the locale's decimal point, of one or more bytes, written
 * as '.': printf's digits, signs, exponent, inf and nan are ASCII letters, digits, '+', '-'
 * and spaces, whatever LC_NUMERIC says. */
static void c_point(char *s)
{
    char *w = s;
    while (*s) {
        unsigned char ch = (unsigned char)*s;
        if ((ch >= '0' && ch <= '9') || (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z')
            || ch == '+' || ch == '-' || ch == ' ') {
            *w++ = *s++;
            continue;
        }
        *w++ = '.';
        while (*s && !((*s >= '0' && *s <= '9') || *s == 'e' || *s == 'E' || *s == ' '))
            s++;
    }
    *w = '\0';
}

/* One conversion (spec: "%" flags width precision length conv, conv its last character) of
 * the next argument of *ap into out; floating-point ones in the C locale's form. */
static void format_one(char *out, size_t room, const char *spec, const char *length, char conv,
                       va_list *ap)
{
    int ll = strcmp(length, "ll") == 0, l = strcmp(length, "l") == 0;
    int z = strcmp(length, "z") == 0;
    switch (conv) {
    case 'd':
    case 'i':
        if (ll)
            snprintf(out, room, spec, va_arg(*ap, long long));
        else if (l)
            snprintf(out, room, spec, va_arg(*ap, long));
        else if (z)
            snprintf(out, room, spec, va_arg(*ap, size_t));
        else
            snprintf(out, room, spec, va_arg(*ap, int));
        break;
    case 'u':
    case 'x':
    case 'X':
    case 'o':
        if (ll)
            snprintf(out, room, spec, va_arg(*ap, unsigned long long));
        else if (l)
            snprintf(out, room, spec, va_arg(*ap, unsigned long));
        else if (z)
            snprintf(out, room, spec, va_arg(*ap, size_t));
        else
            snprintf(out, room, spec, va_arg(*ap, unsigned));
        break;
    case 'c':
        snprintf(out, room, spec, va_arg(*ap, int));
        break;
    case 's':
        snprintf(out, room, spec, va_arg(*ap, const char *));
        break;
    case 'p':
        snprintf(out, room, spec, va_arg(*ap, void *));
        break;
    default: /* f F e E g G a A */
        snprintf(out, room, spec, va_arg(*ap, double));
        c_point(out);
    }
}

/* vsnprintf(buf, size, fmt, *ap) for the conversions the models use (d i u x X o c s p and
 * the floating-point ones, with flags, width, precision, '*' and the lengths l ll z), every
 * number written as in the C locale: the same message under any LC_NUMERIC. */
static void format_message(char *buf, size_t size, const char *fmt, va_list *ap)
{
    size_t at = 0;
    while (*fmt && at + 1 < size) {
        char spec[48], length[3] = "";
        size_t k = 0, n = 0;
        if (*fmt != '%' || fmt[1] == '%') {
            buf[at++] = *fmt;
            fmt += *fmt == '%' ? 2 : 1;
            continue;
        }
        spec[k++] = *fmt++;
        while (*fmt && strchr("-+ #0123456789.*", *fmt) && k < 20) {
            if (*fmt == '*') { /* a width or precision argument, written into the spec */
                int w = snprintf(spec + k, sizeof spec - 4 - k, "%d", va_arg(*ap, int));
                k += w > 0 ? (size_t)w : 0;
                fmt++;
            } else {
                spec[k++] = *fmt++;
            }
        }
        while (*fmt && strchr("hlzjtL", *fmt) && n < 2) {
            length[n++] = *fmt;
            spec[k++] = *fmt++;
        }
        length[n] = '\0';
        if (*fmt == '\0')
            break;
        spec[k++] = *fmt;
        spec[k] = '\0';
        format_one(buf + at, size - at, spec, length, *fmt++, ap);
        at += strlen(buf + at);
    }
    buf[at] = '\0';
}

void fmu_log(Instance *c, fmi2Status status, const char *fmt, ...)
{
    Layer *l = (Layer *)c;
    if (c == NULL || c->cb.logger == NULL || l->quiet)
        return;
    int always = status == fmi2Discard || status == fmi2Error || status == fmi2Fatal;
    int wanted = status == fmi2OK ? l->log_all : (l->log_all || l->log_error);
    if (!always && !(c->logging_on && wanted))
        return;
    char buf[1024], escaped[2 * sizeof buf];
    va_list ap;
    va_start(ap, fmt);
    format_message(buf, sizeof buf, fmt, &ap);
    va_end(ap);
    /* FMI 2.0 loggers are printf-like (fmpy's formats the message with its varargs): every '%'
     * of the finished message (a file name, say) is doubled so that it reaches the log as is */
    size_t k = 0;
    for (const char *s = buf; *s; s++) {
        escaped[k++] = *s;
        if (*s == '%')
            escaped[k++] = '%';
    }
    escaped[k] = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->instance_name ? c->instance_name : "", status,
                 status == fmi2OK ? "logAll" : "logError", escaped);
}

void *fmu_calloc(Instance *c, size_t n, size_t size)
{
    if (n == 0 || size == 0)
        n = size = 1;
    if (c->cb.allocateMemory)
        return c->cb.allocateMemory(n, size);
    return calloc(n, size);
}

void fmu_free(Instance *c, void *p)
{
    if (p == NULL)
        return;
    if (c->cb.freeMemory)
        c->cb.freeMemory(p);
    else
        free(p);
}

/* v as Python's repr(v) writes it (the shortest digits that read back as v; an exponent below
 * 1e-4 and from 1e16; ".0" on a whole number), so a message reads like the numpy core's. */
const char *fmu_repr(char *buf, double v)
{
    char e[40], digits[20];
    int p, nd = 0;
    if (v != v)
        return strcpy(buf, "nan");
    if (isinf(v))
        return strcpy(buf, v > 0 ? "inf" : "-inf");
    for (p = 1; p < 17; p++) {
        snprintf(e, sizeof e, "%.*e", p - 1, v);
        if (strtod(e, NULL) == v)
            break;
    }
    snprintf(e, sizeof e, "%.*e", p - 1, v); /* [-]d.ddde[+-]xx */
    const char *s = e + (e[0] == '-');
    for (; *s != 'e'; s++) /* the digits, whatever decimal point the locale writes */
        if (*s >= '0' && *s <= '9')
            digits[nd++] = *s;
    int x = atoi(s + 1);
    char *o = buf;
    if (e[0] == '-')
        *o++ = '-';
    if (x < -4 || x >= 16) {
        *o++ = digits[0];
        if (nd > 1) {
            *o++ = '.';
            memcpy(o, digits + 1, (size_t)nd - 1);
            o += nd - 1;
        }
        sprintf(o, "e%c%02d", x < 0 ? '-' : '+', x < 0 ? -x : x);
        return buf;
    }
    if (x < 0) {
        *o++ = '0';
        *o++ = '.';
        for (int i = 0; i < -x - 1; i++)
            *o++ = '0';
        memcpy(o, digits, (size_t)nd);
        o += nd;
    } else {
        for (int i = 0; i <= x; i++)
            *o++ = i < nd ? digits[i] : '0';
        *o++ = '.';
        if (nd > x + 1) {
            memcpy(o, digits + x + 1, (size_t)(nd - x - 1));
            o += nd - x - 1;
        } else {
            *o++ = '0';
        }
    }
    *o = '\0';
    return buf;
}

char *fmu_strdup(Instance *c, const char *s)
{
    size_t n = strlen(s) + 1;
    char *p = fmu_calloc(c, n, 1);
    if (p)
        memcpy(p, s, n);
    return p;
}

/* ------------------------------------------------------------------------------ helpers */

static const char *phase_name(Phase p)
{
    switch (p) {
    case PHASE_INSTANTIATED:
        return "instantiated";
    case PHASE_INITIALIZATION:
        return "initialization mode";
    case PHASE_STEP:
        return "step/event mode";
    case PHASE_CONTINUOUS:
        return "continuous-time mode";
    case PHASE_TERMINATED:
        return "terminated";
    default:
        return "error";
    }
}

/* The phases (bit set) in which `fn` may be called; otherwise fmi2Error with a message. */
#define P(x) (1u << (x))
static int allowed(Instance *c, unsigned phases, const char *fn)
{
    if (c == NULL)
        return 0;
    if (phases & P(c->phase))
        return 1;
    fmu_log(c, fmi2Error, "%s: %s is not allowed in %s", MODEL_IDENTIFIER_STRING, fn,
            phase_name(c->phase));
    return 0;
}
#define ANY_LIVE                                                                                   \
    (P(PHASE_INSTANTIATED) | P(PHASE_INITIALIZATION) | P(PHASE_STEP) | P(PHASE_CONTINUOUS)         \
     | P(PHASE_TERMINATED))

static fmi2Status unsupported(fmi2Component comp, const char *fn)
{
    Instance *c = comp;
    if (c)
        fmu_log(c, fmi2Error, "%s: %s is not supported by this FMU", MODEL_IDENTIFIER_STRING, fn);
    return fmi2Error;
}

static void reset_values(Instance *c)
{
    for (int i = 0; i < N_VARS; i++) {
        c->real[i] = MODEL_VARS[i].start_real;
        c->integer[i] = MODEL_VARS[i].start_integer;
        if (MODEL_VARS[i].type == VAR_STRING) {
            fmu_free(c, c->string[i]);
            c->string[i] =
                fmu_strdup(c, MODEL_VARS[i].start_string ? MODEL_VARS[i].start_string : "");
        }
    }
}

static void free_strings(Instance *c)
{
    for (int i = 0; i < N_VARS; i++) {
        fmu_free(c, c->string[i]);
        c->string[i] = NULL;
    }
}

static int strings_ok(Instance *c)
{
    for (int i = 0; i < N_VARS; i++)
        if (MODEL_VARS[i].type == VAR_STRING && c->string[i] == NULL)
            return 0;
    return 1;
}

/* ME, and CS of a model with direct feedthrough: outputs from the current inputs/state. */
static void refresh(Instance *c)
{
    Layer *l = (Layer *)c;
#if !FEEDTHROUGH
    /* A model without direct feedthrough (the plant, the trajectory) answers in initialization
     * mode with the outputs its parameters give at the start time, as the pythonfmu FMUs do (a
     * Jacobi master passes them on before fmi2ExitInitializationMode): model_exit_initialization
     * run quietly, on the parameters set so far. A bad parameter leaves the start values; it is
     * reported when initialization mode is left. */
    if (c->phase == PHASE_INITIALIZATION) {
        l->quiet = 1;
        (void)model_exit_initialization(c);
        l->quiet = 0;
        return;
    }
#endif
    if (!l->outputs_dirty)
        return;
    if (c->phase != PHASE_STEP && c->phase != PHASE_CONTINUOUS && c->phase != PHASE_TERMINATED)
        return;
    if (c->type == fmi2ModelExchange || FEEDTHROUGH)
        model_outputs(c);
    l->outputs_dirty = 0;
}

/* ---------------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *c = comp;
    Layer *l = comp;
    if (!allowed(c, ANY_LIVE | P(PHASE_ERROR), "fmi2SetDebugLogging"))
        return fmi2Error;
    c->logging_on = loggingOn;
    if (nCategories == 0) {
        l->log_all = l->log_error = 1;
        return fmi2OK;
    }
    if (loggingOn)
        l->log_all = l->log_error = 0; /* only the categories listed */
    if (categories == NULL) {
        fmu_log(c, fmi2Error, "%s: fmi2SetDebugLogging: categories is NULL",
                MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    for (size_t i = 0; i < nCategories; i++) {
        const char *cat = categories[i];
        if (cat && strcmp(cat, "logAll") == 0)
            l->log_all = loggingOn ? 1 : 0;
        else if (cat && strcmp(cat, "logError") == 0)
            l->log_error = loggingOn ? 1 : 0;
        else {
            fmu_log(c, fmi2Error,
                    "%s: fmi2SetDebugLogging: unknown log category '%s' (known: "
                    "logAll, logError)",
                    MODEL_IDENTIFIER_STRING, cat ? cat : "(null)");
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL)
        return NULL;
    Instance probe; /* enough of an instance to log through */
    memset(&probe, 0, sizeof probe);
    probe.cb = *functions;
    probe.instance_name = (char *)(instanceName ? instanceName : "");
    Layer probe_layer;
    memset(&probe_layer, 0, sizeof probe_layer);
    probe_layer.inst = probe;
    Instance *pc = &probe_layer.inst;
    if (instanceName == NULL || instanceName[0] == '\0') {
        fmu_log(pc, fmi2Error, "%s: fmi2Instantiate: missing instance name",
                MODEL_IDENTIFIER_STRING);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fmu_log(pc, fmi2Error, "%s: fmi2Instantiate: guid %s does not match the FMU's %s",
                MODEL_IDENTIFIER_STRING, fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
#ifdef MODEL_EXCHANGE
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
#else
    if (fmuType != fmi2CoSimulation) {
#endif
        fmu_log(pc, fmi2Error, "%s: fmi2Instantiate: interface type %d is not supported",
                MODEL_IDENTIFIER_STRING, (int)fmuType);
        return NULL;
    }
    Layer *l = fmu_calloc(pc, 1, sizeof(Layer));
    if (l == NULL) {
        fmu_log(pc, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
        return NULL;
    }
    Instance *c = &l->inst;
    c->cb = *functions;
    c->type = fmuType;
    c->logging_on = loggingOn;
    l->log_all = l->log_error = 1;
    l->next_event = -1.0;
    c->instance_name = fmu_strdup(c, instanceName);
    c->phase = PHASE_INSTANTIATED;
    reset_values(c);
    if (c->instance_name == NULL || !strings_ok(c)) {
        fmu_log(pc, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
        free_strings(c);
        fmu_free(c, c->instance_name);
        fmu_free(c, l);
        return NULL;
    }
    c->model = model_new(c);
    if (c->model == NULL) {
        fmu_log(c, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
        free_strings(c);
        fmu_free(c, c->instance_name);
        fmu_free(c, l);
        return NULL;
    }
    l->outputs_dirty = 1;
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Instance *c = comp;
    if (c == NULL)
        return;
    if (c->model)
        model_free(c);
    c->model = NULL;
    free_strings(c);
    fmu_free(c, c->instance_name);
    c->instance_name = NULL;
    fmi2CallbackFreeMemory release = c->cb.freeMemory;
    if (release)
        release(c);
    else
        free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *c = comp;
    (void)toleranceDefined;
    (void)tolerance;
    if (!allowed(c, P(PHASE_INSTANTIATED), "fmi2SetupExperiment"))
        return fmi2Error;
    if (!isfinite(startTime)
        || (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))) {
        fmu_log(c, fmi2Error,
                "%s: fmi2SetupExperiment: start time %.17g / stop time %.17g "
                "invalid (finite, stop >= start)",
                MODEL_IDENTIFIER_STRING, startTime, stopTime);
        return fmi2Error;
    }
    c->start_time = c->time = startTime;
    c->stop_time_defined = stopTimeDefined ? 1 : 0;
    c->stop_time = stopTimeDefined ? stopTime : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    Instance *c = comp;
    if (!allowed(c, P(PHASE_INSTANTIATED), "fmi2EnterInitializationMode"))
        return fmi2Error;
    c->phase = PHASE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    Instance *c = comp;
    Layer *l = comp;
    if (!allowed(c, P(PHASE_INITIALIZATION), "fmi2ExitInitializationMode"))
        return fmi2Error;
    fmi2Status s = model_exit_initialization(c);
    if (s > fmi2Warning) {
        c->phase = PHASE_ERROR;
        return s == fmi2Fatal ? fmi2Fatal : fmi2Error;
    }
    c->phase = PHASE_STEP; /* CS: stepping; ME: event mode */
    l->outputs_dirty = 1;
#ifdef MODEL_EXCHANGE
    if (c->type == fmi2ModelExchange)
        l->next_event = model_next_event_time(c);
#endif
    return s;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    Instance *c = comp;
    if (!allowed(c, P(PHASE_STEP) | P(PHASE_CONTINUOUS), "fmi2Terminate"))
        return fmi2Error;
    refresh(c);
    c->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    Instance *c = comp;
    Layer *l = comp;
    if (!allowed(c, ANY_LIVE | P(PHASE_ERROR), "fmi2Reset"))
        return fmi2Error;
    if (c->model)
        model_free(c);
    c->model = NULL;
    reset_values(c);
    c->time = c->start_time = c->stop_time = 0.0;
    c->stop_time_defined = 0;
    l->next_event = -1.0;
    c->model = strings_ok(c) ? model_new(c) : NULL;
    if (c->model == NULL) {
        fmu_log(c, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
        c->phase = PHASE_ERROR;
        return fmi2Error;
    }
    c->phase = PHASE_INSTANTIATED;
    l->outputs_dirty = 1;
    return fmi2OK;
}

/* ------------------------------------------------------------------------- get and set */

static int check_vr(Instance *c, fmi2ValueReference vr, VarType type, const char *fn)
{
    static const char *const type_names[] = {"Real", "Integer", "String"};
    if (vr >= (fmi2ValueReference)N_VARS) {
        fmu_log(c, fmi2Error, "%s: %s: unknown value reference %u", MODEL_IDENTIFIER_STRING, fn,
                (unsigned)vr);
        return 0;
    }
    if (MODEL_VARS[vr].type != type) {
        fmu_log(c, fmi2Error, "%s: %s: variable %s (value reference %u) is a %s, not a %s",
                MODEL_IDENTIFIER_STRING, fn, MODEL_VARS[vr].name, (unsigned)vr,
                type_names[MODEL_VARS[vr].type], type_names[type]);
        return 0;
    }
    return 1;
}

#define GET_PHASES                                                                                 \
    (P(PHASE_INSTANTIATED) | P(PHASE_INITIALIZATION) | P(PHASE_STEP) | P(PHASE_CONTINUOUS)         \
     | P(PHASE_TERMINATED) | P(PHASE_ERROR))

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Instance *c = comp;
    if (!allowed(c, GET_PHASES, "fmi2GetReal"))
        return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return unsupported(comp, "fmi2GetReal(NULL)");
    refresh(c);
    for (size_t i = 0; i < nvr; i++) {
        if (!check_vr(c, vr[i], VAR_REAL, "fmi2GetReal"))
            return fmi2Error;
        value[i] = c->real[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    Instance *c = comp;
    if (!allowed(c, GET_PHASES, "fmi2GetInteger"))
        return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return unsupported(comp, "fmi2GetInteger(NULL)");
    refresh(c);
    for (size_t i = 0; i < nvr; i++) {
        if (!check_vr(c, vr[i], VAR_INTEGER, "fmi2GetInteger"))
            return fmi2Error;
        value[i] = c->integer[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    Instance *c = comp;
    (void)vr;
    (void)value;
    if (!allowed(c, GET_PHASES, "fmi2GetBoolean"))
        return fmi2Error;
    if (nvr == 0)
        return fmi2OK;
    fmu_log(c, fmi2Error,
            "%s: fmi2GetBoolean: unknown value reference %u (this FMU has no "
            "Boolean variables)",
            MODEL_IDENTIFIER_STRING, (unsigned)vr[0]);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    Instance *c = comp;
    if (!allowed(c, GET_PHASES, "fmi2GetString"))
        return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return unsupported(comp, "fmi2GetString(NULL)");
    refresh(c);
    for (size_t i = 0; i < nvr; i++) {
        if (!check_vr(c, vr[i], VAR_STRING, "fmi2GetString"))
            return fmi2Error;
        value[i] = c->string[vr[i]];
    }
    return fmi2OK;
}

/* May the variable vr be set now?  Parameters before the end of initialization, inputs in
 * every live phase, outputs never. */
static int settable(Instance *c, fmi2ValueReference vr, const char *fn)
{
    const VarInfo *v = &MODEL_VARS[vr];
    if (v->causality == VAR_OUTPUT) {
        fmu_log(c, fmi2Error, "%s: %s: variable %s is an output and cannot be set",
                MODEL_IDENTIFIER_STRING, fn, v->name);
        return 0;
    }
    if (v->causality == VAR_PARAMETER && c->phase != PHASE_INSTANTIATED
        && c->phase != PHASE_INITIALIZATION) {
        fmu_log(c, fmi2Error, "%s: %s: parameter %s is fixed; it cannot be set in %s",
                MODEL_IDENTIFIER_STRING, fn, v->name, phase_name(c->phase));
        return 0;
    }
    return 1;
}

#define SET_PHASES                                                                                 \
    (P(PHASE_INSTANTIATED) | P(PHASE_INITIALIZATION) | P(PHASE_STEP) | P(PHASE_CONTINUOUS))

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Instance *c = comp;
    Layer *l = comp;
    fmi2Status status = fmi2OK;
    if (!allowed(c, SET_PHASES, "fmi2SetReal"))
        return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return unsupported(comp, "fmi2SetReal(NULL)");
    for (size_t i = 0; i < nvr; i++)
        if (!check_vr(c, vr[i], VAR_REAL, "fmi2SetReal") || !settable(c, vr[i], "fmi2SetReal"))
            return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        c->real[vr[i]] = value[i];
        if (MODEL_VARS[vr[i]].causality == VAR_INPUT && !isfinite(value[i])
            && c->type == fmi2ModelExchange) {
            fmu_log(c, fmi2Discard, "%s: non-finite input %s = %g at t = %.17g",
                    MODEL_IDENTIFIER_STRING, MODEL_VARS[vr[i]].name, value[i], c->time);
            status = fmi2Discard;
        }
    }
    if (nvr > 0)
        l->outputs_dirty = 1;
    return status;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    Instance *c = comp;
    Layer *l = comp;
    if (!allowed(c, SET_PHASES, "fmi2SetInteger"))
        return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return unsupported(comp, "fmi2SetInteger(NULL)");
    for (size_t i = 0; i < nvr; i++)
        if (!check_vr(c, vr[i], VAR_INTEGER, "fmi2SetInteger")
            || !settable(c, vr[i], "fmi2SetInteger"))
            return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        c->integer[vr[i]] = value[i];
    if (nvr > 0)
        l->outputs_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    Instance *c = comp;
    (void)value;
    if (!allowed(c, SET_PHASES, "fmi2SetBoolean"))
        return fmi2Error;
    if (nvr == 0)
        return fmi2OK;
    fmu_log(c, fmi2Error,
            "%s: fmi2SetBoolean: unknown value reference %u (this FMU has no "
            "Boolean variables)",
            MODEL_IDENTIFIER_STRING, (unsigned)vr[0]);
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    Instance *c = comp;
    Layer *l = comp;
    if (!allowed(c, SET_PHASES, "fmi2SetString"))
        return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return unsupported(comp, "fmi2SetString(NULL)");
    for (size_t i = 0; i < nvr; i++) {
        if (!check_vr(c, vr[i], VAR_STRING, "fmi2SetString")
            || !settable(c, vr[i], "fmi2SetString"))
            return fmi2Error;
        if (value[i] == NULL) {
            fmu_log(c, fmi2Error, "%s: fmi2SetString: NULL value for %s", MODEL_IDENTIFIER_STRING,
                    MODEL_VARS[vr[i]].name);
            return fmi2Error;
        }
    }
    for (size_t i = 0; i < nvr; i++) {
        char *copy = fmu_strdup(c, value[i]);
        if (copy == NULL) {
            fmu_log(c, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
            return fmi2Error;
        }
        fmu_free(c, c->string[vr[i]]);
        c->string[vr[i]] = copy;
    }
    if (nvr > 0)
        l->outputs_dirty = 1;
    return fmi2OK;
}

/* ------------------------------------------------------------------------------ FMU state
 * Layout (native byte order; a state is for the same FMU on the same platform):
 *   "AUVCFMU1" | u64 total size | u32 N_VARS | u32 guid length | guid bytes
 *   | double time, start_time, stop_time | i32 stop_time_defined, phase, outputs_dirty, type
 *   | double next_event | double real[N_VARS] | i32 integer[N_VARS]
 *   | per String variable: u64 length, bytes | u64 model size, model bytes */

typedef struct {
    unsigned char *p;
    size_t at, size;
    int ok;
} Cursor;

static void put(Cursor *w, const void *src, size_t n)
{
    if (w->p)
        memcpy(w->p + w->at, src, n);
    w->at += n;
}

static void get(Cursor *r, void *dst, size_t n)
{
    if (!r->ok || r->at + n > r->size || r->at + n < r->at) {
        r->ok = 0;
        return;
    }
    memcpy(dst, r->p + r->at, n);
    r->at += n;
}

/* Writes the state into w (w->p NULL: only counts its size). */
static void write_state(const Instance *c, Cursor *w)
{
    const Layer *l = (const Layer *)c;
    uint64_t total = 0, n64;
    uint32_t nvars = N_VARS, glen = (uint32_t)strlen(MODEL_GUID);
    int32_t i32;
    size_t total_at;
    put(w, STATE_MAGIC, 8);
    total_at = w->at;
    put(w, &total, sizeof total);
    put(w, &nvars, sizeof nvars);
    put(w, &glen, sizeof glen);
    put(w, MODEL_GUID, glen);
    put(w, &c->time, sizeof(double));
    put(w, &c->start_time, sizeof(double));
    put(w, &c->stop_time, sizeof(double));
    i32 = c->stop_time_defined;
    put(w, &i32, sizeof i32);
    i32 = (int32_t)c->phase;
    put(w, &i32, sizeof i32);
    i32 = l->outputs_dirty;
    put(w, &i32, sizeof i32);
    i32 = (int32_t)c->type;
    put(w, &i32, sizeof i32);
    put(w, &l->next_event, sizeof(double));
    put(w, c->real, sizeof c->real);
    for (int i = 0; i < N_VARS; i++) {
        i32 = c->integer[i];
        put(w, &i32, sizeof i32);
    }
    for (int i = 0; i < N_VARS; i++) {
        if (MODEL_VARS[i].type != VAR_STRING)
            continue;
        n64 = strlen(c->string[i]);
        put(w, &n64, sizeof n64);
        put(w, c->string[i], (size_t)n64);
    }
    n64 = model_state_size(c);
    put(w, &n64, sizeof n64);
    if (w->p)
        model_state_save(c, w->p + w->at);
    w->at += (size_t)n64;
    total = w->at;
    if (w->p)
        memcpy(w->p + total_at, &total, sizeof total);
}

static SavedState *save_state(Instance *c)
{
    Cursor w = {NULL, 0, 0, 1};
    write_state(c, &w);
    SavedState *s = fmu_calloc(c, 1, sizeof(SavedState) + w.at);
    if (s == NULL)
        return NULL;
    s->size = w.at;
    w.p = s->data;
    w.at = 0;
    write_state(c, &w);
    return s;
}

/* The state's header (magic, total size, number of variables, the guid of this FMU); 0 with
 * a message if it is not a state of this FMU. */
static int read_header(Instance *c, Cursor *r, size_t size, const char *fn)
{
    char magic[8], guid[128];
    uint64_t total = 0;
    uint32_t nvars = 0, glen = 0;
    get(r, magic, 8);
    get(r, &total, sizeof total);
    get(r, &nvars, sizeof nvars);
    get(r, &glen, sizeof glen);
    if (!r->ok || memcmp(magic, STATE_MAGIC, 8) != 0 || total != size || nvars != N_VARS
        || glen >= sizeof guid) {
        fmu_log(c, fmi2Error, "%s: %s: not a state of this FMU (bad header or size %zu)",
                MODEL_IDENTIFIER_STRING, fn, size);
        return 0;
    }
    get(r, guid, glen);
    guid[glen] = '\0';
    if (!r->ok || strcmp(guid, MODEL_GUID) != 0) {
        fmu_log(c, fmi2Error, "%s: %s: the state is of another FMU (guid %s)",
                MODEL_IDENTIFIER_STRING, fn, guid);
        return 0;
    }
    return 1;
}

/* The String values of a checked state from r (at its strings) into c. */
static int restore_strings(Instance *c, Cursor *r)
{
    uint64_t n64 = 0;
    for (int i = 0; i < N_VARS; i++) {
        if (MODEL_VARS[i].type != VAR_STRING)
            continue;
        get(r, &n64, sizeof n64);
        char *copy = fmu_calloc(c, (size_t)n64 + 1, 1);
        if (copy == NULL) {
            fmu_log(c, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
            return 0;
        }
        memcpy(copy, r->p + r->at, (size_t)n64);
        r->at += (size_t)n64;
        fmu_free(c, c->string[i]);
        c->string[i] = copy;
    }
    return 1;
}

static fmi2Status load_state(Instance *c, const unsigned char *data, size_t size, const char *fn)
{
    Layer *l = (Layer *)c;
    Cursor r = {(unsigned char *)data, 0, size, 1};
    uint64_t n64 = 0;
    int32_t i32 = 0, defined = 0, phase = 0, dirty = 0, type = 0;
    double time = 0, start = 0, stop = 0, next_event = -1;
    if (!read_header(c, &r, size, fn))
        return fmi2Error;
    get(&r, &time, sizeof time);
    get(&r, &start, sizeof start);
    get(&r, &stop, sizeof stop);
    get(&r, &defined, sizeof defined);
    get(&r, &phase, sizeof phase);
    get(&r, &dirty, sizeof dirty);
    get(&r, &type, sizeof type);
    get(&r, &next_event, sizeof next_event);
    if (r.ok && type != (int32_t)c->type) {
        fmu_log(c, fmi2Error, "%s: %s: the state is of a %s instance, this one is %s",
                MODEL_IDENTIFIER_STRING, fn,
                type == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation",
                c->type == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation");
        return fmi2Error;
    }
    double real[N_VARS];
    int integer[N_VARS];
    get(&r, real, sizeof real);
    for (int i = 0; i < N_VARS; i++) {
        get(&r, &i32, sizeof i32);
        integer[i] = i32;
    }
    /* strings: check the whole rest before changing anything */
    size_t strings_at = r.at;
    for (int i = 0; i < N_VARS && r.ok; i++) {
        if (MODEL_VARS[i].type != VAR_STRING)
            continue;
        get(&r, &n64, sizeof n64);
        if (!r.ok || n64 > r.size - r.at)
            r.ok = 0;
        else
            r.at += (size_t)n64;
    }
    get(&r, &n64, sizeof n64);
    if (!r.ok || n64 != r.size - r.at || phase < PHASE_INSTANTIATED || phase > PHASE_ERROR) {
        fmu_log(c, fmi2Error, "%s: %s: truncated or corrupt state", MODEL_IDENTIFIER_STRING, fn);
        return fmi2Error;
    }
    size_t model_at = r.at;
    /* the model first (it may refuse), then the layer's values */
    int stepping = phase == PHASE_STEP || phase == PHASE_CONTINUOUS || phase == PHASE_TERMINATED;
    fmi2Status s = model_state_load(c, data + model_at, (size_t)n64, stepping);
    if (s > fmi2Warning) {
        fmu_log(c, fmi2Error, "%s: %s: the model refused the state", MODEL_IDENTIFIER_STRING, fn);
        return fmi2Error;
    }
    r.at = strings_at;
    if (!restore_strings(c, &r))
        return fmi2Error;
    memcpy(c->real, real, sizeof real);
    memcpy(c->integer, integer, sizeof integer);
    c->time = time;
    c->start_time = start;
    c->stop_time = stop;
    c->stop_time_defined = defined;
    c->phase = (Phase)phase;
    l->outputs_dirty = dirty;
    l->next_event = next_event;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Instance *c = comp;
    if (!allowed(c, GET_PHASES, "fmi2GetFMUstate"))
        return fmi2Error;
    if (FMUstate == NULL)
        return unsupported(comp, "fmi2GetFMUstate(NULL)");
    SavedState *s = save_state(c);
    if (s == NULL) {
        fmu_log(c, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    fmu_free(c, *FMUstate);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    Instance *c = comp;
    if (!allowed(c, GET_PHASES, "fmi2SetFMUstate"))
        return fmi2Error;
    if (FMUstate == NULL) {
        fmu_log(c, fmi2Error, "%s: fmi2SetFMUstate: NULL state", MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    SavedState *s = FMUstate;
    return load_state(c, s->data, s->size, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Instance *c = comp;
    if (c == NULL)
        return fmi2Error;
    if (FMUstate == NULL)
        return fmi2OK;
    fmu_free(c, *FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    Instance *c = comp;
    if (!allowed(c, GET_PHASES, "fmi2SerializedFMUstateSize"))
        return fmi2Error;
    if (FMUstate == NULL || size == NULL)
        return unsupported(comp, "fmi2SerializedFMUstateSize(NULL)");
    *size = ((SavedState *)FMUstate)->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    Instance *c = comp;
    if (!allowed(c, GET_PHASES, "fmi2SerializeFMUstate"))
        return fmi2Error;
    if (FMUstate == NULL || serializedState == NULL)
        return unsupported(comp, "fmi2SerializeFMUstate(NULL)");
    SavedState *s = FMUstate;
    if (size < s->size) {
        fmu_log(c, fmi2Error,
                "%s: fmi2SerializeFMUstate: buffer of %zu bytes, the state needs "
                "%zu",
                MODEL_IDENTIFIER_STRING, size, s->size);
        return fmi2Error;
    }
    memcpy(serializedState, s->data, s->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    Instance *c = comp;
    if (!allowed(c, GET_PHASES, "fmi2DeSerializeFMUstate"))
        return fmi2Error;
    if (serializedState == NULL || FMUstate == NULL)
        return unsupported(comp, "fmi2DeSerializeFMUstate(NULL)");
    /* check it by loading it into a copy of the current state, then keep the bytes */
    SavedState *current = save_state(c);
    if (current == NULL) {
        fmu_log(c, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    fmi2Status s =
        load_state(c, (const unsigned char *)serializedState, size, "fmi2DeSerializeFMUstate");
    load_state(c, current->data, current->size, "fmi2DeSerializeFMUstate");
    fmu_free(c, current);
    if (s != fmi2OK)
        return s;
    SavedState *copy = fmu_calloc(c, 1, sizeof(SavedState) + size);
    if (copy == NULL) {
        fmu_log(c, fmi2Error, "%s: out of memory", MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    copy->size = size;
    memcpy(copy->data, serializedState, size);
    fmu_free(c, *FMUstate);
    *FMUstate = copy;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return unsupported(comp, "fmi2GetDirectionalDerivative");
}

/* ------------------------------------------------------------------------ Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(comp, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(comp, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *c = comp;
    Layer *l = comp;
    double t = currentCommunicationPoint, h = communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (c == NULL)
        return fmi2Error;
    if (c->type != fmi2CoSimulation)
        return unsupported(comp, "fmi2DoStep (Model Exchange)");
    if (!allowed(c, P(PHASE_STEP), "fmi2DoStep"))
        return fmi2Error;
    if (!(h > 0.0) || !isfinite(h)) {
        fmu_log(c, fmi2Discard,
                "%s: step size h = %g must be > 0 (step rejected, state kept at "
                "t = %.17g)",
                MODEL_IDENTIFIER_STRING, h, c->time);
        return fmi2Discard;
    }
    if (!isfinite(t) || fabs(t - c->time) > TIME_TOL * fmax(1.0, fabs(t))) {
        fmu_log(c, fmi2Discard, "%s: step from t = %.17g rejected: the FMU is at t = %.17g",
                MODEL_IDENTIFIER_STRING, t, c->time);
        return fmi2Discard;
    }
    if (c->stop_time_defined && t + h > c->stop_time + TIME_TOL * fmax(1.0, fabs(c->stop_time))) {
        fmu_log(c, fmi2Discard,
                "%s: step from t = %.17g by h = %.17g rejected: it ends past "
                "the stop time %.17g of fmi2SetupExperiment",
                MODEL_IDENTIFIER_STRING, t, h, c->stop_time);
        return fmi2Discard;
    }
    for (int i = 0; i < N_VARS; i++) {
        if (MODEL_VARS[i].causality == VAR_INPUT && MODEL_VARS[i].type == VAR_REAL
            && !isfinite(c->real[i])) {
            fmu_log(c, fmi2Discard,
                    "%s: non-finite input %s = %g at t = %.17g (step rejected, "
                    "state kept)",
                    MODEL_IDENTIFIER_STRING, MODEL_VARS[i].name, c->real[i], t);
            return fmi2Discard;
        }
    }
    refresh(c);
    double saved = c->time;
    c->time = t;
    fmi2Status s = model_do_step(c, h);
    if (s > fmi2Warning) {
        c->time = saved;
        if (s == fmi2Error || s == fmi2Fatal)
            c->phase = PHASE_ERROR;
        return s;
    }
    c->time = t + h;
    l->outputs_dirty = 0;
    return s;
}

fmi2Status fmi2CancelStep(fmi2Component comp) { return unsupported(comp, "fmi2CancelStep"); }

/* A status this FMU cannot give (it never runs a step asynchronously): fmi2Discard, as FMI
 * 2.0 section 4.2.3 asks ("the information is not available"), not fmi2Error, which would
 * tell the host the instance is broken. */
static fmi2Status unavailable(fmi2Component comp, const char *fn)
{
    Instance *c = comp;
    if (c == NULL)
        return fmi2Error;
    fmu_log(c, fmi2Discard,
            "%s: %s: this status is not available (doStep never returns "
            "fmi2Pending)",
            MODEL_IDENTIFIER_STRING, fn);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    return unavailable(comp, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *c = comp;
    if (c && s == fmi2LastSuccessfulTime && value) {
        *value = c->time;
        return fmi2OK;
    }
    return unavailable(comp, "fmi2GetRealStatus (other than fmi2LastSuccessfulTime)");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return unavailable(comp, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *c = comp;
    if (c && s == fmi2Terminated && value) {
        *value = fmi2False;
        return fmi2OK;
    }
    return unavailable(comp, "fmi2GetBooleanStatus (other than fmi2Terminated)");
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return unavailable(comp, "fmi2GetStringStatus");
}

/* ----------------------------------------------------------------------- Model Exchange */

#define ME_ONLY(c, fn)                                                                             \
    do {                                                                                           \
        if ((c) == NULL)                                                                           \
            return fmi2Error;                                                                      \
        if ((c)->type != fmi2ModelExchange)                                                        \
            return unsupported((c), fn " (Co-Simulation)");                                        \
    } while (0)

fmi2Status fmi2EnterEventMode(fmi2Component comp)
{
    Instance *c = comp;
    ME_ONLY(c, "fmi2EnterEventMode");
    if (!allowed(c, P(PHASE_STEP) | P(PHASE_CONTINUOUS), "fmi2EnterEventMode"))
        return fmi2Error;
    c->phase = PHASE_STEP;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info)
{
    Instance *c = comp;
    Layer *l = comp;
    ME_ONLY(c, "fmi2NewDiscreteStates");
    if (!allowed(c, P(PHASE_STEP), "fmi2NewDiscreteStates"))
        return fmi2Error;
    if (info == NULL)
        return unsupported(comp, "fmi2NewDiscreteStates(NULL)");
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
#ifdef MODEL_EXCHANGE
    double te = model_next_event_time(c);
    if (te >= 0.0 && c->time >= te - TIME_TOL * fmax(1.0, fabs(te))) {
        model_event_update(c);
        l->outputs_dirty = 1;
        info->valuesOfContinuousStatesChanged = fmi2True;
        te = model_next_event_time(c);
    }
    l->next_event = te;
    if (te >= 0.0 && te > c->time) {
        info->nextEventTimeDefined = fmi2True;
        info->nextEventTime = te;
    }
#else
    (void)l;
#endif
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp)
{
    Instance *c = comp;
    ME_ONLY(c, "fmi2EnterContinuousTimeMode");
    if (!allowed(c, P(PHASE_STEP), "fmi2EnterContinuousTimeMode"))
        return fmi2Error;
    c->phase = PHASE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    Instance *c = comp;
    (void)noSetFMUStatePriorToCurrentPoint;
    ME_ONLY(c, "fmi2CompletedIntegratorStep");
    if (!allowed(c, P(PHASE_CONTINUOUS), "fmi2CompletedIntegratorStep"))
        return fmi2Error;
    if (enterEventMode)
        *enterEventMode = fmi2False;
    if (terminateSimulation)
        *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time)
{
    Instance *c = comp;
    Layer *l = comp;
    ME_ONLY(c, "fmi2SetTime");
    if (!allowed(c,
                 P(PHASE_INITIALIZATION) | P(PHASE_STEP) | P(PHASE_CONTINUOUS)
                     | P(PHASE_INSTANTIATED),
                 "fmi2SetTime"))
        return fmi2Error;
    if (!isfinite(time)) {
        fmu_log(c, fmi2Error, "%s: fmi2SetTime: time %g is not finite", MODEL_IDENTIFIER_STRING,
                time);
        return fmi2Error;
    }
    c->time = time;
    l->outputs_dirty = 1;
    return fmi2OK;
}

#define ME_PHASES                                                                                  \
    (P(PHASE_INITIALIZATION) | P(PHASE_STEP) | P(PHASE_CONTINUOUS) | P(PHASE_TERMINATED))

static int check_nx(Instance *c, size_t nx, const char *fn)
{
    if (nx == (size_t)N_STATES)
        return 1;
    fmu_log(c, fmi2Error, "%s: %s: %zu states asked for, the FMU has %d", MODEL_IDENTIFIER_STRING,
            fn, nx, N_STATES);
    return 0;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx)
{
    Instance *c = comp;
    Layer *l = comp;
    ME_ONLY(c, "fmi2SetContinuousStates");
    if (!allowed(c, P(PHASE_STEP) | P(PHASE_CONTINUOUS), "fmi2SetContinuousStates"))
        return fmi2Error;
    if (!check_nx(c, nx, "fmi2SetContinuousStates"))
        return fmi2Error;
#if N_STATES > 0
    if (x == NULL)
        return unsupported(comp, "fmi2SetContinuousStates(NULL)");
    for (size_t i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            static const unsigned vrs[] = STATE_VRS;
            fmu_log(c, fmi2Discard, "%s: fmi2SetContinuousStates: state %s = %g is not finite",
                    MODEL_IDENTIFIER_STRING, MODEL_VARS[vrs[i]].name, x[i]);
            return fmi2Discard;
        }
    }
    model_set_states(c, x);
#else
    (void)x;
#endif
    l->outputs_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx)
{
    Instance *c = comp;
    ME_ONLY(c, "fmi2GetContinuousStates");
    if (!allowed(c, ME_PHASES, "fmi2GetContinuousStates"))
        return fmi2Error;
    if (!check_nx(c, nx, "fmi2GetContinuousStates"))
        return fmi2Error;
#if N_STATES > 0
    if (x == NULL)
        return unsupported(comp, "fmi2GetContinuousStates(NULL)");
    refresh(c); /* in initialization mode: the states the parameters set so far give */
    model_get_states(c, x);
#else
    (void)x;
#endif
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[], size_t nx)
{
    Instance *c = comp;
    ME_ONLY(c, "fmi2GetDerivatives");
    if (!allowed(c, ME_PHASES, "fmi2GetDerivatives"))
        return fmi2Error;
    if (!check_nx(c, nx, "fmi2GetDerivatives"))
        return fmi2Error;
#if N_STATES > 0
    if (derivatives == NULL)
        return unsupported(comp, "fmi2GetDerivatives(NULL)");
    refresh(c);
    model_derivatives(c, derivatives);
#else
    (void)derivatives;
#endif
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x_nominal[], size_t nx)
{
    Instance *c = comp;
    ME_ONLY(c, "fmi2GetNominalsOfContinuousStates");
    if (!allowed(c, ANY_LIVE, "fmi2GetNominalsOfContinuousStates"))
        return fmi2Error;
    if (!check_nx(c, nx, "fmi2GetNominalsOfContinuousStates"))
        return fmi2Error;
    for (size_t i = 0; i < nx; i++)
        x_nominal[i] = 1.0;
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni)
{
    Instance *c = comp;
    (void)eventIndicators;
    ME_ONLY(c, "fmi2GetEventIndicators");
    if (!allowed(c, ME_PHASES, "fmi2GetEventIndicators"))
        return fmi2Error;
    if (ni != 0) {
        fmu_log(c, fmi2Error, "%s: fmi2GetEventIndicators: %zu asked for, the FMU has none",
                MODEL_IDENTIFIER_STRING, ni);
        return fmi2Error;
    }
    return fmi2OK;
}
