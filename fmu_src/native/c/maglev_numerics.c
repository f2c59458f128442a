/* Numerics of the native controllers (see maglev_numerics.h): the operations and their order
 * follow fmu_src/runtime/numerics.py; results agree with numpy's to round-off (matrix products
 * are summed in index order here, in BLAS order there). */
#include "maglev_numerics.h"

#include <math.h>
#include <string.h>

#define PADE_ORDER 6
#ifndef M_PI
#define M_PI 3.14159265358979323846 /* = Python's math.pi as a double */
#endif

static void matmul(int n, const double *a, const double *b, double *out) {
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++) s += a[i * n + k] * b[k * n + j];
            out[i * n + j] = s;
        }
}

/* Solve a x = b for n x n a, b (row-major, overwritten): LU with partial pivoting (as LAPACK's
 * dgesv); the solution into b. */
static void solve(int n, double *a, double *b) {
    for (int k = 0; k < n; k++) {
        int p = k;
        for (int i = k + 1; i < n; i++)
            if (fabs(a[i * n + k]) > fabs(a[p * n + k])) p = i;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double t = a[k * n + j];
                a[k * n + j] = a[p * n + j];
                a[p * n + j] = t;
                t = b[k * n + j];
                b[k * n + j] = b[p * n + j];
                b[p * n + j] = t;
            }
        for (int i = k + 1; i < n; i++) {
            double f = a[i * n + k] / a[k * n + k];
            a[i * n + k] = f;
            for (int j = k + 1; j < n; j++) a[i * n + j] -= f * a[k * n + j];
            for (int j = 0; j < n; j++) b[i * n + j] -= f * b[k * n + j];
        }
    }
    for (int j = 0; j < n; j++)
        for (int i = n - 1; i >= 0; i--) {
            double s = b[i * n + j];
            for (int k = i + 1; k < n; k++) s -= a[i * n + k] * b[k * n + j];
            b[i * n + j] = s / a[i * n + i];
        }
}

int expm(int n, const double *a, double *out, double *work) {
    double coeffs[PADE_ORDER + 1], signed_coeffs[PADE_ORDER + 1];
    coeffs[0] = 1.0;
    for (int k = 1; k <= PADE_ORDER; k++)
        coeffs[k] = coeffs[k - 1] * (PADE_ORDER - k + 1) / (k * (2 * PADE_ORDER - k + 1));
    for (int k = 0; k <= PADE_ORDER; k++) signed_coeffs[k] = (k % 2 ? -1.0 : 1.0) * coeffs[k];

    int nn = n * n;
    double norm = 0.0; /* ||a||_1: the largest column sum of |a| */
    for (int j = 0; j < n; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += fabs(a[i * n + j]);
        if (s > norm || isnan(s)) norm = s;
    }
    if (!isfinite(norm)) return -1;
    int s = 0;
    if (norm > 0.5 && isfinite(norm / 0.5)) { /* (C leaves frexp's exponent of inf open) */
        frexp(norm / 0.5, &s);
        if (s < 0) s = 0;
    }
    double scale = pow(2.0, s);
    if (!isfinite(scale)) return -2; /* 2^1024: Python's 2.0**s raises OverflowError */
    double *x = work, *power = work + nn, *next = work + 2 * nn, *num = work + 3 * nn,
           *den = work + 4 * nn;
    for (int i = 0; i < nn; i++) x[i] = a[i] / scale;
    memset(num, 0, nn * sizeof *num);
    memset(den, 0, nn * sizeof *den);
    memset(power, 0, nn * sizeof *power);
    for (int i = 0; i < n; i++) num[i * n + i] = den[i * n + i] = power[i * n + i] = 1.0;
    for (int k = 1; k <= PADE_ORDER; k++) {
        matmul(n, power, x, next);
        memcpy(power, next, nn * sizeof *power);
        for (int i = 0; i < nn; i++) {
            num[i] += coeffs[k] * power[i];
            den[i] += signed_coeffs[k] * power[i];
        }
    }
    solve(n, den, num);
    for (int k = 0; k < s; k++) {
        matmul(n, num, num, next);
        memcpy(num, next, nn * sizeof *num);
    }
    memcpy(out, num, nn * sizeof *out);
    return 0;
}

int zoh(int n, const double *a, const double *b, double h, double *ad, double *bd, double *work) {
    int m = n + 1;
    double *aug = work, *e = work + m * m;
    memset(aug, 0, m * m * sizeof *aug);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) aug[i * m + j] = a[i * n + j] * h;
        aug[i * m + n] = b[i] * h;
    }
    int status = expm(m, aug, e, work + 2 * m * m);
    if (status != 0) return status;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) ad[i * n + j] = e[i * m + j];
        bd[i] = e[i * m + n];
    }
    return 0;
}

double attitude_error(double theta, double theta_final) {
    const double two_pi = 2.0 * M_PI;
    double d = fmod(fabs(theta - theta_final), two_pi);
    double other = two_pi - d;
    return other < d ? other : d;
}

static uint64_t mix(uint64_t z) {
    z ^= z >> 30;
    z *= 0xBF58476D1CE4E5B9ull;
    z ^= z >> 27;
    z *= 0x94D049BB133111EBull;
    z ^= z >> 31;
    return z;
}

static double uniform(uint64_t seed, uint64_t m) {
    return ((double)(mix(seed + m * 0x9E3779B97F4A7C15ull) >> 11) + 0.5) * 0x1p-53;
}

double sensor_normal(uint64_t seed, uint64_t j) {
    double u1 = uniform(seed, 2 * j + 1), u2 = uniform(seed, 2 * j + 2);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}
