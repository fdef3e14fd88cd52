/* A co-simulation host with no Python: loads FMI 2.0 co-simulation FMUs with dlopen(RTLD_NOW)
 * (LoadLibrary on Windows) and runs them with the Gauss-Seidel fixed-step algorithm of
 * auvcosim's master.  Portable C99: it builds for Linux (x86_64, aarch64) and Windows, so the
 * FMUs' win64 and aarch64-linux binaries are run, not only compiled (tests/c/test_platforms.py
 * runs it under Wine and qemu-user).
 *
 *   host PLAN OUT.csv
 *
 * PLAN is a text file, one directive a line (tests/c/test_c_host.py writes it from the SSD):
 *   step H                          communication step (every unit)
 *   stop T                          stop time (steps = round(T / H))
 *   fmu NAME LIBRARY GUID RESOURCES one unit, in dependency order (sources first)
 *   real U VR VALUE                 a Real parameter of unit U (0-based, order of the fmu lines)
 *   integer U VR VALUE              an Integer parameter
 *   string U VR VALUE               a String parameter (the rest of the line; may be empty)
 *   connect SU SVR DU DVR           a Real output of unit SU to a Real input of unit DU
 *   record U VR NAME                a Real output written to OUT.csv as column NAME
 *   replay K                        after the row of step K, serialize every unit's FMU state
 *                                   (fmi2GetFMUstate, fmi2SerializeFMUstate); at the end,
 *                                   deserialize and set it and run steps K..N again: every
 *                                   recorded value must repeat bit for bit (else exit 1)
 *
 * At t_k = k H (never accumulated), for each unit in order, its outputs are read and passed on
 * to the inputs they are connected to (so a feedthrough unit, later in the order, computes its
 * outputs from this point's inputs); then every unit steps from t_k to t_k + H.  The row of
 * t_k holds the outputs read at t_k.  Initialization propagates the same way in initialization
 * mode, and once more after fmi2ExitInitializationMode.  Any status above fmi2Warning ends the
 * run with a message naming the unit and the call, and exit code 1.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifdef _WIN32
#include <windows.h>
typedef HMODULE Library;
static Library open_library(const char *path) { return LoadLibraryA(path); }
static void *library_symbol(Library lib, const char *name) {
    return (void *)(size_t)GetProcAddress(lib, name);
}
static void close_library(Library lib) { FreeLibrary(lib); }
static const char *library_error(void) {
    static char text[32];
    snprintf(text, sizeof text, "error %lu", (unsigned long)GetLastError());
    return text;
}
#else
#include <dlfcn.h>
typedef void *Library;
static Library open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *library_symbol(Library lib, const char *name) { return dlsym(lib, name); }
static void close_library(Library lib) { dlclose(lib); }
static const char *library_error(void) { return dlerror(); }
#endif

#define MAX_UNITS 8
#define MAX_LINKS 256

typedef struct {
    char name[64];
    Library lib;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetStringTYPE *set_string;
    fmi2DoStepTYPE *do_step;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
    fmi2Byte *saved;
    size_t saved_size;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} Unit;

typedef struct { int su, du; fmi2ValueReference svr, dvr; } Link;
typedef struct { int u; fmi2ValueReference vr; char name[64]; } Column;

static Unit units[MAX_UNITS];
static int n_units;
static Link links[MAX_LINKS];
static int n_links;
static Column columns[MAX_LINKS];
static int n_columns;

/* Free every instance and close its library (also after a failure: FMI 2.0 allows
 * fmi2FreeInstance in every state, and the memory-safety test checks it frees everything). */
static void teardown(void) {
    static int done;
    if (done) return;
    done = 1;
    for (int u = 0; u < n_units; u++) {
        if (units[u].c) units[u].free_instance(units[u].c);
        units[u].c = NULL;
        free(units[u].saved);
        if (units[u].lib) close_library(units[u].lib);
    }
}

static void fail(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fputs("host: error: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    teardown();
    exit(1);
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s %d %s] ", instance ? instance : "?", (int)status,
            category ? category : "");
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static void check(fmi2Status s, const Unit *u, const char *call) {
    if (s > fmi2Warning) fail("%s: %s returned status %d", u->name, call, (int)s);
}

static void *symbol(Unit *u, const char *name) {
    void *f = library_symbol(u->lib, name);
    if (!f) fail("%s: no symbol %s", u->name, name);
    return f;
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void load(Unit *u, const char *library, const char *guid, const char *resources) {
    u->lib = open_library(library);
    if (!u->lib) fail("%s: cannot load %s: %s", u->name, library, library_error());
    u->instantiate = (fmi2InstantiateTYPE *)symbol(u, "fmi2Instantiate");
    u->setup = (fmi2SetupExperimentTYPE *)symbol(u, "fmi2SetupExperiment");
    u->enter_init = (fmi2EnterInitializationModeTYPE *)symbol(u, "fmi2EnterInitializationMode");
    u->exit_init = (fmi2ExitInitializationModeTYPE *)symbol(u, "fmi2ExitInitializationMode");
    u->set_real = (fmi2SetRealTYPE *)symbol(u, "fmi2SetReal");
    u->get_real = (fmi2GetRealTYPE *)symbol(u, "fmi2GetReal");
    u->set_integer = (fmi2SetIntegerTYPE *)symbol(u, "fmi2SetInteger");
    u->set_string = (fmi2SetStringTYPE *)symbol(u, "fmi2SetString");
    u->do_step = (fmi2DoStepTYPE *)symbol(u, "fmi2DoStep");
    u->get_state = (fmi2GetFMUstateTYPE *)symbol(u, "fmi2GetFMUstate");
    u->set_state = (fmi2SetFMUstateTYPE *)symbol(u, "fmi2SetFMUstate");
    u->free_state = (fmi2FreeFMUstateTYPE *)symbol(u, "fmi2FreeFMUstate");
    u->state_size = (fmi2SerializedFMUstateSizeTYPE *)symbol(u, "fmi2SerializedFMUstateSize");
    u->serialize = (fmi2SerializeFMUstateTYPE *)symbol(u, "fmi2SerializeFMUstate");
    u->deserialize = (fmi2DeSerializeFMUstateTYPE *)symbol(u, "fmi2DeSerializeFMUstate");
    u->terminate = (fmi2TerminateTYPE *)symbol(u, "fmi2Terminate");
    u->free_instance = (fmi2FreeInstanceTYPE *)symbol(u, "fmi2FreeInstance");
    u->c = u->instantiate(u->name, fmi2CoSimulation, guid, resources, &callbacks, fmi2False,
                          fmi2False);
    if (!u->c) fail("%s: fmi2Instantiate returned NULL", u->name);
}

/* Pass unit u's outputs on to the inputs they are connected to. */
static void push(int u) {
    for (int i = 0; i < n_links; i++) {
        if (links[i].su != u) continue;
        fmi2Real v;
        check(units[u].get_real(units[u].c, &links[i].svr, 1, &v), &units[u], "fmi2GetReal");
        check(units[links[i].du].set_real(units[links[i].du].c, &links[i].dvr, 1, &v),
              &units[links[i].du], "fmi2SetReal");
    }
}

/* In dependency order, so a feedthrough unit's outputs are read after its inputs were set. */
static void propagate(void) {
    for (int u = 0; u < n_units; u++) push(u);
}

/* Record the columns at time t: to `out` (if not NULL) and to `values` (if not NULL). */
static void record_row(FILE *out, double *values, double t) {
    if (out) fprintf(out, "%.17g", t);
    for (int i = 0; i < n_columns; i++) {
        fmi2Real v;
        check(units[columns[i].u].get_real(units[columns[i].u].c, &columns[i].vr, 1, &v),
              &units[columns[i].u], "fmi2GetReal");
        if (out) fprintf(out, ",%.17g", v);
        if (values) values[i] = v;
    }
    if (out) fputc('\n', out);
}

static void save_states(void) {
    for (int u = 0; u < n_units; u++) {
        Unit *x = &units[u];
        fmi2FMUstate st = NULL;
        check(x->get_state(x->c, &st), x, "fmi2GetFMUstate");
        check(x->state_size(x->c, st, &x->saved_size), x, "fmi2SerializedFMUstateSize");
        x->saved = malloc(x->saved_size);
        if (!x->saved) fail("out of memory");
        check(x->serialize(x->c, st, x->saved, x->saved_size), x, "fmi2SerializeFMUstate");
        check(x->free_state(x->c, &st), x, "fmi2FreeFMUstate");
    }
}

static void restore_states(void) {
    for (int u = 0; u < n_units; u++) {
        Unit *x = &units[u];
        fmi2FMUstate st = NULL;
        check(x->deserialize(x->c, x->saved, x->saved_size, &st), x, "fmi2DeSerializeFMUstate");
        check(x->set_state(x->c, st), x, "fmi2SetFMUstate");
        check(x->free_state(x->c, &st), x, "fmi2FreeFMUstate");
        free(x->saved);
        x->saved = NULL;
    }
}

/* Steps k0..n (rows of the points k0 + 1..n) into `values` (n - k0 rows) and/or `out`. */
static void run(long k0, long n, double h, FILE *out, double *values) {
    for (long k = k0; k < n; k++) {
        for (int u = 0; u < n_units; u++)
            check(units[u].do_step(units[u].c, k * h, h, fmi2True), &units[u], "fmi2DoStep");
        propagate();
        record_row(out, values ? values + (k - k0) * n_columns : NULL, (k + 1) * h);
    }
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fputs("usage: host PLAN OUT.csv\n", stderr);
        return 2;
    }
    FILE *plan = fopen(argv[1], "r");
    if (!plan) fail("%s: cannot open", argv[1]);
    double h = 0, stop = 0;
    long replay = -1;
    char line[4096];
    while (fgets(line, sizeof line, plan)) {
        char a[1024], b[1024], c[1024], name[64];
        int u, su, du;
        unsigned vr, svr, dvr;
        double x;
        int k;
        if (sscanf(line, "step %lf", &h) == 1 || sscanf(line, "stop %lf", &stop) == 1 ||
            sscanf(line, "replay %ld", &replay) == 1)
            continue;
        if (sscanf(line, "fmu %63s %1023s %1023s %1023s", name, a, b, c) == 4) {
            if (n_units == MAX_UNITS) fail("too many units");
            Unit *unit = &units[n_units++];
            strcpy(unit->name, name);
            load(unit, a, b, c);
        } else if (sscanf(line, "real %d %u %lf", &u, &vr, &x) == 3) {
            fmi2ValueReference r = vr;
            check(units[u].set_real(units[u].c, &r, 1, &x), &units[u], "fmi2SetReal");
        } else if (sscanf(line, "integer %d %u %d", &u, &vr, &k) == 3) {
            fmi2ValueReference r = vr;
            fmi2Integer v = k;
            check(units[u].set_integer(units[u].c, &r, 1, &v), &units[u], "fmi2SetInteger");
        } else if (sscanf(line, "string %d %u %n", &u, &vr, &k) == 2) {
            fmi2ValueReference r = vr;
            char *text = line + k;
            text[strcspn(text, "\n")] = '\0';
            fmi2String v = text;
            check(units[u].set_string(units[u].c, &r, 1, &v), &units[u], "fmi2SetString");
        } else if (sscanf(line, "connect %d %u %d %u", &su, &svr, &du, &dvr) == 4) {
            if (n_links == MAX_LINKS) fail("too many connections");
            links[n_links++] = (Link){su, du, svr, dvr};
        } else if (sscanf(line, "record %d %u %63s", &u, &vr, name) == 3) {
            if (n_columns == MAX_LINKS) fail("too many columns");
            columns[n_columns].u = u;
            columns[n_columns].vr = vr;
            strcpy(columns[n_columns++].name, name);
        } else if (line[0] != '\n' && line[0] != '#') {
            fail("%s: cannot read the line: %s", argv[1], line);
        }
    }
    fclose(plan);
    if (!(h > 0) || !(stop > 0) || n_units == 0) fail("%s: needs step, stop and fmu", argv[1]);
    long n_steps = (long)(stop / h + 0.5);

    for (int u = 0; u < n_units; u++) {
        check(units[u].setup(units[u].c, fmi2False, 0.0, 0.0, fmi2True, n_steps * h), &units[u],
              "fmi2SetupExperiment");
        check(units[u].enter_init(units[u].c), &units[u], "fmi2EnterInitializationMode");
    }
    propagate();
    for (int u = 0; u < n_units; u++)
        check(units[u].exit_init(units[u].c), &units[u], "fmi2ExitInitializationMode");

    FILE *out = fopen(argv[2], "w");
    if (!out) fail("%s: cannot write", argv[2]);
    fputs("time", out);
    for (int i = 0; i < n_columns; i++) fprintf(out, ",%s", columns[i].name);
    fputc('\n', out);
    propagate();
    record_row(out, NULL, 0.0);
    if (replay < 0 || replay >= n_steps) {
        run(0, n_steps, h, out, NULL);
    } else {
        size_t n = (size_t)(n_steps - replay) * (size_t)n_columns;
        double *first = malloc(n * sizeof(double)), *again = malloc(n * sizeof(double));
        if (!first || !again) fail("out of memory");
        run(0, replay, h, out, NULL);
        save_states();
        run(replay, n_steps, h, out, first);
        restore_states();
        run(replay, n_steps, h, NULL, again);
        if (memcmp(first, again, n * sizeof(double)) != 0)
            fail("replay from step %ld after a serialized FMU state differs", replay);
        free(first);
        free(again);
    }
    fclose(out);
    for (int u = 0; u < n_units; u++) check(units[u].terminate(units[u].c), &units[u],
                                            "fmi2Terminate");
    teardown();
    return 0;
}
