/* Numerics of the native controllers: the same algorithms as fmu_src/runtime/numerics.py. */
#ifndef MAGLEV_NUMERICS_H
#define MAGLEV_NUMERICS_H

#include <stdint.h>

/* e^a of the n x n row-major `a` into `out` ([6/6] Pade, scaling and squaring, as
 * runtime.numerics.expm); `work` holds 5 n x n matrices. 0 on success, -1 if `a` is not finite,
 * -2 if the scaling 2^s overflows (||a||_1 >= 2^1022). */
int expm(int n, const double *a, double *out, double *work);

/* Exact ZOH of x' = a x + b u (n states, one input) for the step h [s]: ad (n x n), bd (n).
 * `work` holds 7 (n+1) x (n+1) matrices. 0 on success, else expm's error. */
int zoh(int n, const double *a, const double *b, double h, double *ad, double *bd, double *work);

/* rho = |theta - theta_final| wrapped to [0, pi] [rad]. */
double attitude_error(double theta, double theta_final);

/* The n_j ~ N(0, 1) of the sensor model: splitmix64 outputs 2j+1 and 2j+2 of the stream seeded
 * with `seed`, then Box-Muller. */
double sensor_normal(uint64_t seed, uint64_t j);

#endif
