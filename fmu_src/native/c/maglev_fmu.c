/* The FMI 2.0 co-simulation layer of the maglev-lpv native FMUs: instances, the state machine
 * (instantiated -> initialization mode -> step mode -> terminated), get/set by value reference,
 * FMU state (get/set/serialize), logging. The same rules and messages as the pythonfmu runtime
 * (fmu_src/runtime/base.py), but an illegal call returns fmi2Error, which pythonfmu cannot:
 *   - a call illegal in the current phase, an invalid value reference, setting an output, a
 *     fixed parameter after initialization or anything after terminate: fmi2Error, logged;
 *   - a doStep with a bad step size, a communication point that is not the FMU's time, a
 *     non-finite input, an invalid parameter or a numerical failure: fmi2Discard, logged, the
 *     state unchanged; also a step whose end t + h overflows (pythonfmu would step to an
 *     infinite time; here the time stays finite, so every FMU state stays restorable);
 *   - an FMU state of another FMU (in memory or serialized) is refused by its header before
 *     its data, of another size, is read or written;
 *   - invalid parameters at the end of initialization: logged (status fmi2Error), the call
 *     returns fmi2Warning and every doStep discards until they are fixed or the FMU is reset.
 */
#include "maglev_fmu.h"

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define TIME_TOLERANCE 1e-9 /* relative, as the pythonfmu runtime */
#define STATE_MAGIC 0x4D4C5631u /* "MLV1" */

static const char *PHASE_NAMES[] = {"instantiated", "initialization mode", "step mode",
                                    "terminated"};

/* ---- helpers ------------------------------------------------------------------------------ */
double py_min(double a, double b) { return b < a ? b : a; }
double py_max(double a, double b) { return b > a ? b : a; }

void format_real(char *out, double x) {
    if (isnan(x)) { strcpy(out, "nan"); return; }
    if (isinf(x)) { strcpy(out, x > 0 ? "inf" : "-inf"); return; }
    if (x == 0.0) { strcpy(out, signbit(x) ? "-0.0" : "0.0"); return; }
    char buf[40];
    int p;
    for (p = 1; p <= 17; p++) { /* the shortest representation that reads back */
        snprintf(buf, sizeof buf, "%.*e", p - 1, x);
        if (strtod(buf, NULL) == x) break;
    }
    int exponent = atoi(strchr(buf, 'e') + 1);
    if (exponent >= -4 && exponent < 16) { /* Python's repr: positional in this range */
        int decimals = p - 1 - exponent;
        snprintf(out, 40, "%.*f", decimals > 0 ? decimals : 0, x);
        if (!strchr(out, '.')) strcat(out, ".0");
    } else {
        char mantissa[24];
        snprintf(mantissa, sizeof mantissa, "%.*e", p - 1, x);
        *strchr(mantissa, 'e') = '\0';
        snprintf(out, 40, "%.23se%c%02d", mantissa, exponent < 0 ? '-' : '+',
                 abs(exponent) % 1000);
    }
}

void append(char *out, const char *fmt, ...) {
    size_t used = strlen(out);
    if (used + 3 >= MESSAGE_SIZE) return;
    if (used) { strcat(out, "; "); used += 2; }
    va_list args;
    va_start(args, fmt);
    vsnprintf(out + used, MESSAGE_SIZE - used, fmt, args);
    va_end(args);
}

void finite_problems(const Data *d, char *out) {
    for (unsigned vr = 0; vr < NV; vr++) {
        const VarInfo *v = &VARS[vr];
        if (v->type == VAR_REAL && v->causality != CAUSALITY_OUTPUT && !isfinite(d->real[vr])) {
            char value[40];
            format_real(value, d->real[vr]);
            append(out, "%s %s = %s is not a finite number",
                   v->causality == CAUSALITY_INPUT ? "input" : "parameter", v->name, value);
        }
    }
}

/* Log `message` with `status` through the host's logger: the text is passed as a printf
 * format without arguments ('%' escaped), as the pythonfmu runtime does. */
static void log_message(Instance *inst, fmi2Status status, const char *message) {
    if (!inst->logger) return;
    char *text = inst->log_text;
    size_t n = 0;
    const char *parts[] = {inst->instance_name, ": ", message};
    for (int k = 0; k < 3; k++)
        for (const char *c = parts[k]; *c && n + 3 < inst->log_size; c++) {
            if (*c == '%') text[n++] = '%';
            text[n++] = *c;
        }
    text[n] = '\0';
    const char *category = status >= fmi2Error ? "logStatusError"
                           : status == fmi2Warning ? "logStatusWarning" : "logAll";
    inst->logger(inst->environment, inst->instance_name, status, category, text);
}

static fmi2Status log_error(Instance *inst, fmi2Status status, const char *fmt, ...) {
    char message[MESSAGE_SIZE];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    log_message(inst, fmi2Error, message);
    return status;
}

static int refuse(Instance *inst, const char *call, int allowed) {
    if (inst->d.phase == allowed) return 0;
    log_error(inst, fmi2Error, "%s is illegal in %s: refused", call, PHASE_NAMES[inst->d.phase]);
    return 1;
}

static void fresh(Instance *inst) {
    memset(&inst->d, 0, sizeof inst->d);
    memset(&inst->cache, 0, sizeof inst->cache);
    for (unsigned vr = 0; vr < NV; vr++) {
        inst->d.real[vr] = START_REAL[vr];
        inst->d.integer[vr] = START_INT[vr];
    }
    inst->d.phase = PHASE_INSTANTIATED;
    model_initialize(inst);
}

/* ---- FMI: platform, logging, instances ----------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    ((Instance *)c)->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    const char *name = instanceName ? instanceName : "instance";
    const char *reason = NULL;
    if (fmuType != fmi2CoSimulation) reason = "only co-simulation is supported";
    else if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0)
        reason = "the GUID does not match the modelDescription (" MODEL_GUID ")";
    if (reason) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              reason);
        return NULL;
    }
    size_t length = strlen(name);
    Instance *inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    inst->log_size = 2 * (length + 2 + MESSAGE_SIZE) + 1; /* every character a '%' */
    inst->instance_name = malloc(length + 1);
    inst->log_text = malloc(inst->log_size);
    if (!inst->instance_name || !inst->log_text) {
        fmi2FreeInstance(inst);
        return NULL;
    }
    memcpy(inst->instance_name, name, length + 1);
    if (functions) {
        inst->logger = functions->logger;
        inst->environment = functions->componentEnvironment;
    }
    inst->logging_on = loggingOn != fmi2False;
    fresh(inst);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = c;
    if (!inst) return;
    free(inst->instance_name);
    free(inst->log_text);
    free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    Instance *inst = c;
    if (!inst) return fmi2Error;
    if (refuse(inst, "setupExperiment", PHASE_INSTANTIATED)) return fmi2Error;
    if (!isfinite(startTime)) {
        char value[40];
        format_real(value, startTime);
        return log_error(inst, fmi2Error, "setupExperiment: start time %s s is not finite: ignored",
                         value);
    }
    inst->d.start_time = inst->d.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = c;
    if (!inst) return fmi2Error;
    if (refuse(inst, "enterInitializationMode", PHASE_INSTANTIATED)) return fmi2Error;
    inst->d.initialized = 0;
    inst->d.phase = PHASE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = c;
    if (!inst) return fmi2Error;
    if (refuse(inst, "exitInitializationMode", PHASE_INITIALIZATION)) return fmi2Error;
    fmi2Status status = fmi2OK;
    inst->message[0] = '\0';
    model_problems(inst, inst->message);
    if (inst->message[0]) {
        log_error(inst, fmi2Error, "invalid at end of initialization (do_step will discard): %s",
                  inst->message);
        status = fmi2Warning;
    }
    inst->d.time = inst->d.start_time;
    model_initialize(inst);
    inst->d.initialized = 1;
    inst->d.phase = PHASE_STEPPING;
    return status;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = c;
    if (!inst) return fmi2Error;
    if (refuse(inst, "terminate", PHASE_STEPPING)) return fmi2Error;
    inst->d.phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = c;
    if (!inst) return fmi2Error;
    fresh(inst);
    return fmi2OK;
}

/* ---- get/set ------------------------------------------------------------------------------- */
static int check_vr(Instance *inst, const char *call, fmi2ValueReference vr, char type) {
    static const char *TYPE_NAMES[] = {['R'] = "Real", ['I'] = "Integer", ['B'] = "Boolean"};
    if (vr >= NV) {
        log_error(inst, fmi2Error, "%s: value reference %u is unknown: refused", call, vr);
        return 0;
    }
    if (VARS[vr].type != type) {
        log_error(inst, fmi2Error, "%s: value reference %u is not a %s ('%s'): refused", call, vr,
                  TYPE_NAMES[(int)type], VARS[vr].name);
        return 0;
    }
    return 1;
}

static int may_set(Instance *inst, fmi2ValueReference vr) {
    const VarInfo *v = &VARS[vr];
    if (inst->d.phase == PHASE_TERMINATED)
        log_error(inst, fmi2Error, "cannot set '%s' after terminate: ignored", v->name);
    else if (v->causality == CAUSALITY_OUTPUT)
        log_error(inst, fmi2Error, "cannot set output '%s': ignored", v->name);
    else if (inst->d.initialized && v->fixed)
        log_error(inst, fmi2Error, "cannot set fixed parameter '%s' after initialization: ignored",
                  v->name);
    else
        return 1;
    return 0;
}

/* Outputs before the end of initialization follow the current variables (as pythonfmu's). */
static void outputs_current(Instance *inst) {
    if (!inst->d.initialized) model_initialize(inst);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Instance *inst = c;
    if (!inst || (nvr && (!vr || !value))) return fmi2Error;
    fmi2Status status = fmi2OK;
    for (size_t k = 0; k < nvr; k++) {
        if (!check_vr(inst, "getReal", vr[k], VAR_REAL)) {
            value[k] = NAN;
            status = fmi2Error;
        } else if (VARS[vr[k]].causality == CAUSALITY_OUTPUT) {
            outputs_current(inst);
            value[k] = model_real_output(inst, vr[k]);
        } else {
            value[k] = inst->d.real[vr[k]];
        }
    }
    return status;
}

static fmi2Status get_int(Instance *inst, const char *call, char type,
                          const fmi2ValueReference vr[], size_t nvr, int value[]) {
    if (!inst || (nvr && (!vr || !value))) return fmi2Error;
    fmi2Status status = fmi2OK;
    for (size_t k = 0; k < nvr; k++) {
        if (!check_vr(inst, call, vr[k], type)) {
            value[k] = 0;
            status = fmi2Error;
        } else if (VARS[vr[k]].causality == CAUSALITY_OUTPUT) {
            outputs_current(inst);
            value[k] = model_integer_output(inst, vr[k]);
        } else {
            value[k] = inst->d.integer[vr[k]];
        }
    }
    return status;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return get_int(c, "getInteger", VAR_INTEGER, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return get_int(c, "getBoolean", VAR_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    Instance *inst = c;
    if (!inst || (nvr && (!vr || !value))) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) { /* no String variables */
        value[k] = "";
        log_error(inst, fmi2Error, "getString: value reference %u is %s: refused", vr[k],
                  vr[k] < NV ? "not a String" : "unknown");
    }
    return nvr ? fmi2Error : fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Instance *inst = c;
    if (!inst || (nvr && (!vr || !value))) return fmi2Error;
    fmi2Status status = fmi2OK;
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(inst, "setReal", vr[k], VAR_REAL) && may_set(inst, vr[k]))
            inst->d.real[vr[k]] = value[k];
        else
            status = fmi2Error;
    }
    return status;
}

static fmi2Status set_int(Instance *inst, const char *call, char type,
                          const fmi2ValueReference vr[], size_t nvr, const int value[]) {
    if (!inst || (nvr && (!vr || !value))) return fmi2Error;
    fmi2Status status = fmi2OK;
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(inst, call, vr[k], type) && may_set(inst, vr[k]))
            inst->d.integer[vr[k]] = type == VAR_BOOLEAN ? value[k] != fmi2False : value[k];
        else
            status = fmi2Error;
    }
    return status;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return set_int(c, "setInteger", VAR_INTEGER, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return set_int(c, "setBoolean", VAR_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    Instance *inst = c;
    if (!inst || (nvr && (!vr || !value))) return fmi2Error;
    for (size_t k = 0; k < nvr; k++)
        log_error(inst, fmi2Error, "setString: value reference %u is %s: refused", vr[k],
                  vr[k] < NV ? "not a String" : "unknown");
    return nvr ? fmi2Error : fmi2OK;
}

/* ---- FMU state ------------------------------------------------------------------------------ */
typedef struct {
    uint32_t magic;
    uint32_t size; /* sizeof(Data) */
    char guid[48];
} StateHeader;

/* MODEL_GUID and its NUL fit the header (C99: a negative array size fails the build). */
typedef char guid_fits_the_header[sizeof MODEL_GUID <= sizeof ((StateHeader *)0)->guid ? 1 : -1];

/* An FMU state, in memory and serialized (the same bytes): the header tells a state of this
 * model from one of another FMU before its Data (of another size) is read or written. */
typedef struct {
    StateHeader header;
    Data d;
} FmuState;

static int ours(const FmuState *s) {
    return s->header.magic == STATE_MAGIC && s->header.size == sizeof(Data) &&
           strncmp(s->header.guid, MODEL_GUID, sizeof s->header.guid) == 0;
}

static int valid_data(const Data *d) {
    return d->phase >= PHASE_INSTANTIATED && d->phase <= PHASE_TERMINATED &&
           (d->initialized == 0 || d->initialized == 1) && isfinite(d->time) &&
           isfinite(d->start_time) && model_state_valid(&d->m);
}

static fmi2Status not_ours(Instance *inst, const char *call) {
    return log_error(inst, fmi2Error, "%s: not a state of this FMU: refused", call);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *inst = c;
    if (!inst || !state) return fmi2Error;
    FmuState *copy = *state;
    if (copy && !ours(copy)) return not_ours(inst, "get FMU state");
    if (!copy) copy = malloc(sizeof *copy);
    if (!copy) return log_error(inst, fmi2Error, "get FMU state: out of memory");
    memset(&copy->header, 0, sizeof copy->header);
    copy->header.magic = STATE_MAGIC;
    copy->header.size = sizeof(Data);
    strncpy(copy->header.guid, MODEL_GUID, sizeof copy->header.guid - 1);
    memcpy(&copy->d, &inst->d, sizeof copy->d); /* with the padding (zero since calloc) */
    *state = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *inst = c;
    if (!inst) return fmi2Error;
    const FmuState *s = state;
    if (!s || !ours(s) || !valid_data(&s->d)) return not_ours(inst, "set FMU state");
    memcpy(&inst->d, &s->d, sizeof inst->d);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    if (!state || !*state) return fmi2OK;
    FmuState *s = *state;
    if (!ours(s)) return c ? not_ours(c, "free FMU state") : fmi2Error;
    s->header.magic = 0; /* a second free of the same state is refused (unless reused) */
    free(s);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)state;
    if (!c || !size) return fmi2Error;
    *size = sizeof(FmuState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    Instance *inst = c;
    if (!inst || !state || !bytes) return fmi2Error;
    if (!ours(state)) return not_ours(inst, "serialize FMU state");
    if (size < sizeof(FmuState))
        return log_error(inst, fmi2Error, "serialize FMU state: %zu bytes are too few", size);
    memcpy(bytes, state, sizeof(FmuState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    Instance *inst = c;
    if (!inst || !state) return fmi2Error;
    FmuState incoming, *copy = *state;
    if (!bytes || size != sizeof incoming)
        return log_error(inst, fmi2Error,
                         "deserialize FMU state: not a state of this FMU (%zu bytes): refused",
                         size);
    memcpy(&incoming, bytes, sizeof incoming);
    if (!ours(&incoming) || !valid_data(&incoming.d) || (copy && !ours(copy)))
        return not_ours(inst, "deserialize FMU state");
    if (!copy) copy = malloc(sizeof *copy);
    if (!copy) return log_error(inst, fmi2Error, "deserialize FMU state: out of memory");
    memcpy(copy, &incoming, sizeof *copy);
    *state = copy;
    return fmi2OK;
}

/* ---- not supported (capability flags false) ------------------------------------------------ */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vu[],
                                        size_t nu, const fmi2ValueReference vk[], size_t nk,
                                        const fmi2Real dvk[], fmi2Real dvu[]) {
    (void)vu, (void)nu, (void)vk, (void)nk, (void)dvk, (void)dvu;
    return c ? log_error(c, fmi2Error, "getDirectionalDerivative is not supported") : fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return c ? log_error(c, fmi2Error, "setRealInputDerivatives is not supported") : fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return c ? log_error(c, fmi2Error, "getRealOutputDerivatives is not supported") : fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return c ? log_error(c, fmi2Error, "cancelStep: no asynchronous step to cancel") : fmi2Error;
}

/* ---- stepping ------------------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *inst = c;
    if (!inst) return fmi2Error;
    if (refuse(inst, "doStep", PHASE_STEPPING)) return fmi2Error;
    char *problems = inst->message;
    char a[40], b[40];
    problems[0] = '\0';
    if (!(isfinite(h) && h > 0)) {
        format_real(a, h);
        append(problems, "communication step size %s s must be finite and > 0", a);
    }
    if (!isfinite(t)) {
        format_real(a, t);
        append(problems, "current time %s s is not finite", a);
    } else if (fabs(t - inst->d.time) > TIME_TOLERANCE * py_max(1.0, fabs(inst->d.time))) {
        format_real(a, t);
        format_real(b, inst->d.time);
        append(problems,
               "communication point %s s is not the FMU's time %s s (only setFMUstate moves the "
               "time)",
               a, b);
    }
    if (isfinite(t) && isfinite(h) && !isfinite(t + h)) {
        format_real(a, t + h);
        append(problems, "the step would end at t + h = %s s: the time must stay finite", a);
    }
    model_problems(inst, problems);
    if (!problems[0] && model_step(inst, t, h, problems) == 0) {
        inst->d.time = t + h;
        return fmi2OK;
    }
    format_real(a, t);
    format_real(b, h);
    return log_error(inst, fmi2Discard, "do_step(t=%s s, h=%s s) discarded: %s", a, b, problems);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    return c ? log_error(c, fmi2Discard, "getStatus: no asynchronous step") : fmi2Error;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = c;
    if (!inst || !value) return fmi2Error;
    if (s != fmi2LastSuccessfulTime)
        return log_error(inst, fmi2Discard, "getRealStatus: status kind %d is not available", s);
    *value = inst->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return c ? log_error(c, fmi2Discard, "getIntegerStatus: no integer status") : fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (!c || !value) return fmi2Error;
    if (s != fmi2Terminated)
        return log_error(c, fmi2Discard, "getBooleanStatus: status kind %d is not available", s);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return c ? log_error(c, fmi2Discard, "getStringStatus: no string status") : fmi2Error;
}
