/* The MagLev plant FMU: J theta'' = sat(tau_cmd) + tau_d(theta), tau_d = sign*s*(tau_d0 +
 * tau_d1 sin theta), classical RK4 with n = ceil(h / max_substep) equal sub-steps per
 * communication step, tau_cmd held (as fmu_src/runtime/plant.py, the same expressions). */
#include <math.h>

#include "maglev_fmu.h"

#define MAX_SUBSTEPS 10000000.0 /* per communication step: refuse steps that would hang the host */

#define P(name) (inst->d.real[VR_##name])

static double saturate(const Instance *inst, double tau) {
    return py_min(py_max(tau, -P(tau_max)), P(tau_max));
}

static double gain(const Instance *inst) { return P(disturbance_sign) * P(disturbance_scale); }

void model_initialize(Instance *inst) {
    inst->d.m.theta = P(theta0);
    inst->d.m.omega = P(omega0);
}

void model_problems(Instance *inst, char *out) {
    char value[40];
    finite_problems(&inst->d, out);
    static const unsigned positive[] = {VR_J, VR_tau_max, VR_max_substep};
    for (int k = 0; k < 3; k++) {
        double x = inst->d.real[positive[k]];
        if (!(x > 0)) {
            format_real(value, x);
            append(out, "parameter %s = %s must be > 0", VARS[positive[k]].name, value);
        }
    }
    if (!(P(disturbance_scale) >= 0)) {
        format_real(value, P(disturbance_scale));
        append(out, "parameter disturbance_scale = %s must be >= 0", value);
    }
    if (P(disturbance_sign) != 1.0 && P(disturbance_sign) != -1.0) {
        format_real(value, P(disturbance_sign));
        append(out, "parameter disturbance_sign = %s must be +1 or -1", value);
    }
}

int model_step(Instance *inst, double t, double h, char *why) {
    (void)t;
    double q = ceil(h / P(max_substep) - 1e-9);
    if (!(q <= MAX_SUBSTEPS)) {
        char value[40];
        format_real(value, h);
        append(why, "step h = %s s needs more than %.0f sub-steps", value, MAX_SUBSTEPS);
        return -1;
    }
    long n = q < 1 ? 1 : (long)q;
    double u = saturate(inst, P(tau_cmd)), dt = h / n;
    double inv_j = 1.0 / P(J), d0 = gain(inst) * P(tau_d0), d1 = gain(inst) * P(tau_d1);
    double th = inst->d.m.theta, om = inst->d.m.omega;
#define ACC(x) ((u + d0 + d1 * sin(x)) * inv_j)
    for (long k = 0; k < n; k++) {
        double k1t = om, k1o = ACC(th);
        double k2t = om + 0.5 * dt * k1o, k2o = ACC(th + 0.5 * dt * k1t);
        double k3t = om + 0.5 * dt * k2o, k3o = ACC(th + 0.5 * dt * k2t);
        double k4t = om + dt * k3o, k4o = ACC(th + dt * k3t);
        th += dt / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t);
        om += dt / 6.0 * (k1o + 2.0 * k2o + 2.0 * k3o + k4o);
    }
#undef ACC
    if (!(isfinite(th) && isfinite(om))) {
        append(why, "the state became non-finite: check J, tau_max, tau_d0, tau_d1 and the inputs");
        return -1;
    }
    inst->d.m.theta = th;
    inst->d.m.omega = om;
    return 0;
}

double model_real_output(Instance *inst, unsigned vr) {
    switch (vr) {
    case VR_theta: return inst->d.m.theta;
    case VR_omega: return inst->d.m.omega;
    case VR_tau_applied: return saturate(inst, P(tau_cmd));
    default: return gain(inst) * (P(tau_d0) + P(tau_d1) * sin(inst->d.m.theta)); /* tau_dist */
    }
}

int model_integer_output(Instance *inst, unsigned vr) {
    (void)inst, (void)vr;
    return 0;
}
