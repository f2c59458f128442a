/* The controller FMUs (as fmu_src/runtime/controllers.py): a rho table controller (LTI or LPV)
 * discretized exactly (ZOH) for every communication step, with the optional anti-windup, and
 * the switching baseline (CONTROLLER_SWITCHING) with bumpless transfer.
 *
 * Timing (no direct feedthrough): doStep(t, h) samples the inputs set before the call,
 * x(t+h) = Ad x(t) + Bd e(t), tau_cmd(t+h) = C x(t+h) + D e(t), rho(t+h) = rho(t).
 * Sensor model (when the FMU has the sensor_* parameters): the controller uses
 * theta_m(j) = theta(t_{j-d}) + sensor_bias + sensor_noise * n_j instead of theta.
 */
#include <math.h>
#include <string.h>

#include "maglev_fmu.h"
#include "maglev_numerics.h"

#define P(name) (inst->d.real[VR_##name])
#define I(name) (inst->d.integer[VR_##name])

static int scheduled(const ControllerTable *tab) { return tab->nrho > 1; }

static double clip(const ControllerTable *tab, double rho) {
    if (!scheduled(tab)) return rho;
    return py_min(py_max(rho, tab->rho[0]), tab->rho[tab->nrho - 1]);
}

/* Where rho (clipped) lies in a table: a fraction t of the way from entry i to entry i + 1
 * (i = 0, t = 0 for a one-entry LTI table). */
typedef struct {
    int i;
    double t;
} Where;

static Where where(const ControllerTable *tab, double rho) {
    Where w = {0, 0.0};
    if (!scheduled(tab)) return w;
    double r = clip(tab, rho);
    int lo = 0, hi = tab->nrho; /* bisect_left */
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (tab->rho[mid] < r) lo = mid + 1;
        else hi = mid;
    }
    int k = lo - 1;
    if (k < 0) k = 0;
    if (k > tab->nrho - 2) k = tab->nrho - 2;
    w.i = k;
    w.t = (r - tab->rho[k]) / (tab->rho[k + 1] - tab->rho[k]);
    return w;
}

/* out = one of the table's matrices (`entries`, `size` doubles per rho entry) at w: linear
 * interpolation. Each matrix is blended only where a step uses it: A and B on a ZOH cache miss,
 * the projector when the anti-windup acts. */
static void blend(const ControllerTable *tab, const double *entries, int size, Where w,
                  double *out) {
    if (!scheduled(tab)) {
        memcpy(out, entries, size * sizeof(double));
        return;
    }
    const double *a = entries + w.i * size, *b = a + size;
    for (int k = 0; k < size; k++) out[k] = (1 - w.t) * a[k] + w.t * b[k];
}

/* (Ad, Bd) for (h, rho) at w, from the cache or computed; NULL (the reason in `why`) if they
 * cannot be computed. */
static const ZohEntry *discrete(Instance *inst, int k, Where w, double rho, double h,
                                char *why) {
    const ControllerTable *tab = &TABLES[k];
    double key = scheduled(tab) ? clip(tab, rho) : 0.0;
    ZohEntry *entries = inst->cache.entries[k];
    for (int e = 0; e < ZOH_CACHE; e++)
        if (entries[e].valid && entries[e].h == h && entries[e].rho == key) return &entries[e];
    ZohEntry *slot = &entries[inst->cache.next[k]];
    inst->cache.next[k] = (inst->cache.next[k] + 1) % ZOH_CACHE;
    slot->valid = 0;
    int n = tab->order;
    double a[NX_MAX * NX_MAX], b[NX_MAX];
    blend(tab, tab->A, n * n, w, a);
    blend(tab, tab->B, n, w, b);
    int status = zoh(n, a, b, h, slot->ad, slot->bd, inst->cache.work);
    if (status != 0) {
        append(why, status == -1 ? "expm: matrix has non-finite entries"
                                 : "expm: ||A h||_1 >= 2^1022: the scaling 2^s overflows");
        return NULL;
    }
    slot->h = h;
    slot->rho = key;
    slot->valid = 1;
    return slot;
}

static double dot(int n, const double *a, const double *b) {
    double s = 0.0;
    for (int k = 0; k < n; k++) s += a[k] * b[k];
    return s;
}

#ifdef VR_sensor_bias
#define HAS_SENSOR 1
#else
#define HAS_SENSOR 0
#endif

/* The attitude the controller uses for the next doStep: theta_m(j) (no noise at
 * initialization, `step` = 0). */
static double measured(const Instance *inst, int step) {
#if HAS_SENSOR
    const ModelState *s = &inst->d.m;
    int d = I(sensor_delay);
    double theta = P(theta);
    if (step && d > 0) theta = s->line[(s->samples + 1) % (d + 1)];
    theta = theta + P(sensor_bias);
    if (step && P(sensor_noise) != 0.0)
        theta = theta + P(sensor_noise) * sensor_normal((uint64_t)I(sensor_seed),
                                                        (uint64_t)s->samples);
    return theta;
#else
    (void)step;
    return P(theta);
#endif
}

/* (e, unclipped rho) from the inputs and the measured attitude [rad]. */
static void error(const Instance *inst, int step, double *e, double *rho) {
    double theta = measured(inst, step);
    *e = P(theta_ref) - theta;
#ifdef VR_schedule
    if (I(schedule) == 1) {
        *rho = attitude_error(P(theta_ref), P(theta_final));
        return;
    }
#endif
    *rho = attitude_error(theta, P(theta_final));
}

void model_initialize(Instance *inst) {
    ModelState *s = &inst->d.m;
    double e, rho;
    error(inst, 0, &e, &rho);
    memset(s->x, 0, sizeof s->x);
#if CONTROLLER_SWITCHING
    s->mode = rho < P(rho_switch) ? 1 : 0;
#else
    s->mode = 0;
#endif
    const ControllerTable *tab = &TABLES[s->mode];
    Where w = where(tab, rho);
    double c[NX_MAX], dd;
    blend(tab, tab->C, tab->order, w, c);
    blend(tab, tab->D, 1, w, &dd);
    s->tau = dot(tab->order, c, s->x[s->mode]) + dd * e;
    s->rho = clip(tab, rho);
    s->samples = 0;
#if HAS_SENSOR
    int d = I(sensor_delay);
    if (d < 0 || d > SENSOR_DELAY_MAX) d = SENSOR_DELAY_MAX;
    for (int k = 0; k <= d; k++) s->line[k] = P(theta);
#endif
}

void model_problems(Instance *inst, char *out) {
    char value[40];
    finite_problems(&inst->d, out);
    if (!(P(tau_max) > 0)) {
        format_real(value, P(tau_max));
        append(out, "parameter tau_max = %s must be > 0", value);
    }
#ifdef VR_schedule
    if (I(schedule) != 0 && I(schedule) != 1)
        append(out, "parameter schedule = %d must be 0 or 1", I(schedule));
#endif
#if CONTROLLER_SWITCHING
    if (!(P(rho_switch) >= 0)) {
        format_real(value, P(rho_switch));
        append(out, "parameter rho_switch = %s must be >= 0", value);
    }
    if (!(P(rho_hysteresis) >= 0)) {
        format_real(value, P(rho_hysteresis));
        append(out, "parameter rho_hysteresis = %s must be >= 0", value);
    }
#endif
#if HAS_SENSOR
    if (!(P(sensor_noise) >= 0)) {
        format_real(value, P(sensor_noise));
        append(out, "parameter sensor_noise = %s must be >= 0", value);
    }
    if (I(sensor_seed) < 0) /* an FMI Integer: <= 2147483647 */
        append(out, "parameter sensor_seed = %d must be in [0, 2147483647]", I(sensor_seed));
    if (I(sensor_delay) < 0 || I(sensor_delay) > SENSOR_DELAY_MAX)
        append(out, "parameter sensor_delay = %d must be in [0, %d]", I(sensor_delay),
               SENSOR_DELAY_MAX);
#endif
}

int model_step(Instance *inst, double t, double h, char *why) {
    (void)t;
    ModelState *s = &inst->d.m;
    if (s->samples == INT64_MAX) { /* only a restored state can get here */
        append(why, "the doStep counter of the sensor model is exhausted (reset the instance)");
        return -1;
    }
    double e, rho;
    error(inst, 1, &e, &rho);
    int mode = s->mode;
    double x0[NX_MAX], x[NX_MAX] = {0}, c[NX_MAX], dd;
#if CONTROLLER_SWITCHING
    if (mode == 0 && rho < P(rho_switch)) mode = 1;
    else if (mode == 1 && rho > P(rho_switch) + P(rho_hysteresis)) mode = 0;
#endif
    const ControllerTable *tab = &TABLES[mode];
    int n = tab->order;
    Where w = where(tab, rho);
    blend(tab, tab->C, n, w, c);
    blend(tab, tab->D, 1, w, &dd);
    memcpy(x0, s->x[mode], sizeof x0);
#if CONTROLLER_SWITCHING
    if (mode != s->mode) { /* the incoming state: bumpless, or zero */
        double cc = dot(n, c, c);
        memset(x0, 0, sizeof x0);
        if (I(bumpless) && cc > 0)
            for (int k = 0; k < n; k++) x0[k] = c[k] * (s->tau - dd * e) / cc;
    }
#endif
    const ZohEntry *z = discrete(inst, mode, w, rho, h, why);
    if (!z) return -1;
    for (int i = 0; i < n; i++) x[i] = dot(n, &z->ad[i * n], x0) + z->bd[i] * e;
    double tau = dot(n, c, x) + dd * e;
    if (I(anti_windup) && fabs(tau) > P(tau_max)) {
        double projector[NX_MAX * NX_MAX], dx[NX_MAX], slow[NX_MAX];
        blend(tab, tab->P, n * n, w, projector);
        for (int i = 0; i < n; i++) dx[i] = x[i] - x0[i];
        for (int i = 0; i < n; i++) slow[i] = dot(n, &projector[i * n], dx);
        if (dot(n, c, slow) * tau > 0.0) {
            for (int i = 0; i < n; i++) x[i] = x[i] - slow[i];
            tau = dot(n, c, x) + dd * e;
        }
    }
    int finite = isfinite(tau);
    for (int i = 0; i < n; i++) finite = finite && isfinite(x[i]);
    if (!finite) {
        append(why, "controller state became non-finite");
        return -1;
    }
    memcpy(s->x[mode], x, sizeof x);
    s->tau = tau;
    s->rho = clip(tab, rho);
    s->mode = mode;
#if HAS_SENSOR
    int d = I(sensor_delay);
    s->line[s->samples % (d + 1)] = P(theta);
#endif
    s->samples++;
    return 0;
}

double model_real_output(Instance *inst, unsigned vr) {
    return vr == VR_tau_cmd ? inst->d.m.tau : inst->d.m.rho;
}

int model_integer_output(Instance *inst, unsigned vr) {
    (void)vr;
    return inst->d.m.mode; /* the switching controller's "mode" */
}
