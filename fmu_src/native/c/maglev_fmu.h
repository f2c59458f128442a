/* maglev-lpv native FMU runtime: the instance, the variable table and the model interface.
 *
 * One FMU = this FMI layer (maglev_fmu.c) + numerics (maglev_numerics.c) + one model source
 * (maglev_plant.c, maglev_controller.c or maglev_reference.c) + the generated model_data.h /
 * model_data.c (value references, start values, controller tables). C99 and libm only; every
 * array is sized at build time from the generated data; nothing is allocated in fmi2DoStep.
 */
#ifndef MAGLEV_FMU_H
#define MAGLEV_FMU_H

#include <stddef.h>

#include "fmi2Functions.h"
#include "model_data.h" /* generated: NV, VR_<name>, MODEL_*, the model's ModelState */

enum { VAR_REAL = 'R', VAR_INTEGER = 'I', VAR_BOOLEAN = 'B' };
enum { CAUSALITY_PARAMETER = 'p', CAUSALITY_INPUT = 'i', CAUSALITY_OUTPUT = 'o' };

typedef struct {
    const char *name;
    char type;      /* VAR_REAL | VAR_INTEGER | VAR_BOOLEAN */
    char causality; /* CAUSALITY_* */
    char fixed;     /* 1: variability "fixed" (not settable after initialization) */
} VarInfo;

extern const VarInfo VARS[NV];         /* indexed by value reference */
extern const double START_REAL[NV];    /* start values of the Real parameters and inputs */
extern const int START_INT[NV];        /* start values of the Integer / Boolean parameters */

typedef enum { PHASE_INSTANTIATED, PHASE_INITIALIZATION, PHASE_STEPPING, PHASE_TERMINATED } Phase;

/* Everything an FMU state holds: plain data, copied with memcpy. */
typedef struct {
    double real[NV];   /* Real parameters and inputs (outputs are computed) */
    int integer[NV];   /* Integer and Boolean parameters */
    double start_time; /* [s] */
    double time;       /* [s] the FMU's own time: the next doStep must start here */
    int initialized;
    int phase; /* Phase */
    ModelState m;
} Data;

#define MESSAGE_SIZE 2048

typedef struct {
    Data d;
    ModelCache cache; /* derived data (discretizations): not part of the FMU state */
    char *instance_name; /* a copy, whole (the host's string is only valid in fmi2Instantiate) */
    /* the host's callbacks, copied: the struct fmi2Instantiate points to may not outlive it */
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    int logging_on;
    char message[MESSAGE_SIZE]; /* the message being composed (no allocation while stepping) */
    char *log_text;  /* "<instance name>: <message>" with '%' escaped, log_size bytes */
    size_t log_size;
} Instance;

/* ---- model interface (one model source implements it) ------------------------------------ */
void model_initialize(Instance *inst);           /* initial state/outputs from the variables */
void model_problems(Instance *inst, char *out);  /* "; "-joined problems, "" if valid */
/* Advance over [t, t+h]; 0 on success, else nonzero with the reason in `why` (nothing changed). */
int model_step(Instance *inst, double t, double h, char *why);
double model_real_output(Instance *inst, unsigned vr);
int model_integer_output(Instance *inst, unsigned vr);

/* ---- helpers shared by the model sources ---------------------------------------------- */
void format_real(char *out, double x);        /* Python repr of a float: 0.1, 1e-06, nan */
void append(char *out, const char *fmt, ...); /* "; "-separated append, bounded */
void finite_problems(const Data *d, char *out);
double py_min(double a, double b); /* Python min/max: the first argument unless the other wins */
double py_max(double a, double b);

#endif
