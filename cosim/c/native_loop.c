/* The master's stepping loop (cosim/master.py CoSimulation._loop) for three native FMUs, and the
 * CSV rows of a trajectory as np.savetxt(fmt="%.17g", delimiter=",") writes them.
 *
 * maglev_loop runs rows [k, k_end) of the same FMI calls in the same order, through the fmi2
 * function pointers the Python slaves bind, on the same bus; the caller checks for a stop between
 * chunks. A status above fmi2Warning stops it: failed = (FMU, call, status), see the enums. */

#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);

typedef struct {
    void *component;
    set_real_fn set_real;
    get_real_fn get_real;
    do_step_fn do_step;
    const unsigned int *u_vr;
    size_t nu;
    const double *u;
    const unsigned int *y_vr;
    size_t ny;
    double *y;
} maglev_slave;

enum { REF = 0, CTRL = 1, PLANT = 2 };        /* index in the slaves array */
enum { SET_REAL = 0, DO_STEP = 1, GET_REAL = 2 }; /* the call that refused */
#define FMI2_WARNING 1
#define FMI2_TRUE 1

#define CALL(slave, which, expr)                                                                   \
    do {                                                                                           \
        int status_ = (expr);                                                                      \
        if (status_ > FMI2_WARNING) {                                                              \
            failed[0] = (slave);                                                                   \
            failed[1] = (which);                                                                   \
            failed[2] = status_;                                                                   \
            return k;                                                                              \
        }                                                                                          \
    } while (0)

#define SET(i) CALL(i, SET_REAL, s[i].set_real(s[i].component, s[i].u_vr, s[i].nu, s[i].u))
#define GET(i) CALL(i, GET_REAL, s[i].get_real(s[i].component, s[i].y_vr, s[i].ny, s[i].y))
#define STEP(i, t) CALL(i, DO_STEP, s[i].do_step(s[i].component, (t), h, FMI2_TRUE))

/* Rows k..k_end-1 of n+1 (k_end <= n+1); frames: one row of nbus doubles per frame (Gauss-Seidel:
 * frame 0 after initialization, frame k+1 after row k; Jacobi: frame k after row k's inputs).
 * clock: the bus's time, set to t_k = k h before the steps of row k. Returns the next row. */
long maglev_loop(const maglev_slave *s, const double *bus, size_t nbus, double *clock, double h,
                 long k, long k_end, long n, int jacobi, double *frames, int *failed) {
    const size_t bytes = nbus * sizeof(double);
    if (!jacobi && k == 0)
        memcpy(frames, bus, bytes);
    for (; k < k_end; ++k) {
        SET(CTRL);
        if (jacobi) {
            SET(PLANT);
            GET(PLANT); /* tau_applied = sat(tau_cmd) follows the new input */
            memcpy(frames + (size_t)k * nbus, bus, bytes);
            if (k == n)
                return n + 1;
        }
        const double t = (double)k * h;
        *clock = t;
        STEP(CTRL, t);
        GET(CTRL);
        if (!jacobi)
            SET(PLANT);
        STEP(PLANT, t);
        GET(PLANT);
        STEP(REF, t);
        GET(REF);
        if (!jacobi)
            memcpy(frames + (size_t)(k + 1) * nbus, bus, bytes);
    }
    return k;
}

/* "%.17g" of a finite double, fast and exact. x = m 2^e; with E = floor(log10 |x|) the 17 digits
 * are D = round(|x| 10^q), q = 16 - E, 10^16 <= D < 10^17. 10^q is taken as P 2^b, P the 128-bit
 * truncation (pow10_*: set by maglev_csv_init from exact integers), so |x| 10^q is known to
 * within 2^-70 from below, its fraction read to 64 bits: the rounding is certain unless the
 * fraction is within a few 2^-64 of 1/2, and there (ties included) snprintf decides. */
#define CSV_FIELD_MAX 32 /* at most 24 characters */

static const unsigned long long *pow10_hi, *pow10_lo;
static const int *pow10_exp;
static int pow10_qmin, pow10_qmax;

void maglev_csv_init(const unsigned long long *hi, const unsigned long long *lo, const int *exp2,
                     int qmin, int qmax) {
    pow10_hi = hi;
    pow10_lo = lo;
    pow10_exp = exp2;
    pow10_qmin = qmin;
    pow10_qmax = qmax;
}

__extension__ typedef unsigned __int128 u128;
typedef unsigned long long u64;

/* 64 bits of the 192-bit w[2]:w[1]:w[0] from bit p (0 <= p < 192) up */
static u64 window64(const u64 *w, int p) {
    int i = p / 64, r = p % 64;
    u64 lo = w[i] >> r;
    if (r && i < 2)
        lo |= w[i + 1] << (64 - r);
    return lo;
}

/* The 17 digits D and exponent E of finite x > 0; 0 if only snprintf can tell. */
static int digits17(double x, u64 *digits, int *exp10) {
    u64 bits;
    memcpy(&bits, &x, sizeof bits);
    int biased = (int)(bits >> 52);
    u64 m = bits & ((1ULL << 52) - 1);
    int e; /* x = m 2^e exactly */
    double l2; /* log2 x from below, by less than 0.09 */
    if (biased) {
        m |= 1ULL << 52;
        e = biased - 1075;
        l2 = (biased - 1023) + (double)(m - (1ULL << 52)) * 0x1p-52; /* log2(1 + t) >= t */
    } else {
        e = -1074;
        l2 = log2((double)m) - 1074;
    }
    /* log10 x to within 0.014; a wrong E costs one more round */
    int E = (int)floor(l2 * 0.30102999566398120 + 0.013);
    for (int tries = 0; tries < 3; ++tries) {
        int q = 16 - E;
        if (q < pow10_qmin || q > pow10_qmax)
            return 0;
        u128 lo = (u128)m * pow10_lo[q - pow10_qmin];
        u128 hi = (u128)m * pow10_hi[q - pow10_qmin];
        u128 mid = (lo >> 64) + (u64)hi;
        u64 w[3] = {(u64)lo, (u64)mid, (u64)(hi >> 64) + (u64)(mid >> 64)};
        int s = -(e + pow10_exp[q - pow10_qmin]); /* |x| 10^q ~ w 2^-s */
        if (s < 64 || s > 191)
            return 0;
        u64 integer = window64(w, s), frac = window64(w, s - 64);
        if (s + 64 < 192 && window64(w, s + 64) != 0)
            integer = ~0ULL; /* more than 64 bits: far too large */
        if (integer < 10000000000000000ULL) {
            --E;
            continue;
        }
        if (integer >= 100000000000000000ULL) {
            ++E;
            continue;
        }
        const u64 half = 0x8000000000000000ULL; /* frac is low by less than 2^-64 + 2^-70 */
        if (frac >= half - 4 && frac <= half + 4)
            return 0;
        integer += frac >> 63;
        if (integer == 100000000000000000ULL) {
            integer = 10000000000000000ULL;
            ++E;
        }
        *digits = integer;
        *exp10 = E;
        return 1;
    }
    return 0;
}

static const char PAIRS[] = "00010203040506070809101112131415161718192021222324252627282930313233"
                            "34353637383940414243444546474849505152535455565758596061626364656667"
                            "6869707172737475767778798081828384858687888990919293949596979899";

/* the 8 decimal digits of v < 10^8 */
static void digits8(unsigned v, char *out) {
    for (int i = 6; i >= 0; i -= 2) {
        memcpy(out + i, PAIRS + 2 * (v % 100), 2);
        v /= 100;
    }
}

/* "%.17g" of x into p (finite, nonzero); returns the characters written. */
static int format17(double x, char *p) {
    u64 d;
    int E;
    if (!digits17(fabs(x), &d, &E))
        return snprintf(p, CSV_FIELD_MAX, "%.17g", x);
    char dig[17];
    dig[0] = (char)('0' + d / 10000000000000000ULL);
    d %= 10000000000000000ULL;
    digits8((unsigned)(d / 100000000), dig + 1);
    digits8((unsigned)(d % 100000000), dig + 9);
    int last = 16; /* the last digit kept: trailing zeros go */
    while (last > 0 && dig[last] == '0')
        --last;
    char *start = p;
    if (x < 0)
        *p++ = '-';
    if (E >= -4 && E < 17) {
        if (E >= 0) {
            for (int i = 0; i <= E; ++i)
                *p++ = dig[i];
            if (last > E) {
                *p++ = '.';
                for (int i = E + 1; i <= last; ++i)
                    *p++ = dig[i];
            }
        } else {
            *p++ = '0';
            *p++ = '.';
            for (int i = 0; i < -E - 1; ++i)
                *p++ = '0';
            for (int i = 0; i <= last; ++i)
                *p++ = dig[i];
        }
    } else {
        *p++ = dig[0];
        if (last > 0) {
            *p++ = '.';
            for (int i = 1; i <= last; ++i)
                *p++ = dig[i];
        }
        *p++ = 'e';
        *p++ = E < 0 ? '-' : '+';
        int a = E < 0 ? -E : E;
        if (a >= 100)
            *p++ = (char)('0' + a / 100);
        *p++ = (char)('0' + a / 10 % 10);
        *p++ = (char)('0' + a % 10);
    }
    return (int)(p - start);
}

/* The rows of a C-contiguous (rows, cols) array as "%.17g" values separated by ',', each row
 * ending in '\n', into out (at least rows * cols * CSV_FIELD_MAX bytes), as Python's % formats
 * them: NaN is "nan" whatever its sign. Returns the number of bytes written. */
size_t maglev_csv_rows(const double *data, size_t rows, size_t cols, char *out) {
    char *p = out;
    for (size_t r = 0; r < rows; ++r) {
        for (size_t c = 0; c < cols; ++c) {
            const double x = data[r * cols + c];
            if (isnan(x)) {
                memcpy(p, "nan", 3);
                p += 3;
            } else if (x == 0 || isinf(x)) {
                if (signbit(x))
                    *p++ = '-';
                memcpy(p, x == 0 ? "0" : "inf", x == 0 ? 1 : 3);
                p += x == 0 ? 1 : 3;
            } else {
                p += format17(x, p);
            }
            *p++ = c + 1 < cols ? ',' : '\n';
        }
    }
    return (size_t)(p - out);
}

size_t maglev_csv_field_max(void) { return CSV_FIELD_MAX; }
