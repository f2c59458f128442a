/* The slew reference FMU: theta_ref = theta_start until t_start, then a ramp at `rate` to
 * theta_end (or a step if `step`); theta_final = theta_end (as fmu_src/runtime/reference.py). */
#include <math.h>

#include "maglev_fmu.h"

#define P(name) (inst->d.real[VR_##name])

static double profile(const Instance *inst, double t) {
    if (t < P(t_start)) return P(theta_start);
    double delta = P(theta_end) - P(theta_start);
    if (inst->d.integer[VR_step]) return P(theta_end);
    return P(theta_start) + copysign(py_min(P(rate) * (t - P(t_start)), fabs(delta)), delta);
}

void model_initialize(Instance *inst) { (void)inst; }

void model_problems(Instance *inst, char *out) {
    finite_problems(&inst->d, out);
    if (!inst->d.integer[VR_step] && !(P(rate) > 0)) {
        char value[40];
        format_real(value, P(rate));
        append(out, "parameter rate = %s must be > 0 (or step = true)", value);
    }
}

int model_step(Instance *inst, double t, double h, char *why) {
    (void)inst, (void)t, (void)h, (void)why;
    return 0; /* the outputs are a function of the time, which doStep advances */
}

double model_real_output(Instance *inst, unsigned vr) {
    return vr == VR_theta_ref ? profile(inst, inst->d.time) : P(theta_end);
}

int model_integer_output(Instance *inst, unsigned vr) {
    (void)inst, (void)vr;
    return 0;
}
