/* State of the controller FMUs (maglev_controller.c); NTAB, NX_MAX, SENSOR_DELAY_MAX come from
 * model_data.h, which includes this header after defining them. */
#ifndef MAGLEV_CONTROLLER_H
#define MAGLEV_CONTROLLER_H

#include <stdint.h>

/* One continuous-time controller table e -> tau: x' = A x + B e, tau = C x + D e, linear in rho
 * between the entries; P: the anti-windup slow-mode projectors (computed at build time). */
typedef struct {
    int order;
    int nrho;
    const double *rho; /* [nrho] ascending [rad] */
    const double *A;   /* [nrho][order][order] */
    const double *B;   /* [nrho][order] */
    const double *C;   /* [nrho][order] */
    const double *D;   /* [nrho] */
    const double *P;   /* [nrho][order][order] */
} ControllerTable;

extern const ControllerTable TABLES[NTAB];

typedef struct {
    double x[NTAB][NX_MAX]; /* every table's state; only the active one evolves */
    double tau;             /* tau_cmd [N.m] */
    double rho;             /* rho output [rad] */
    int mode;               /* active table (switching: 0 slewing, 1 pointing) */
    int64_t samples;        /* j: doSteps done (the sensor noise's counter) */
    double line[SENSOR_DELAY_MAX + 1]; /* the sensor's delay line (theta samples [rad]) */
} ModelState;

#define ZOH_CACHE 8 /* discretizations kept per table */

typedef struct {
    double h, rho; /* key: step [s], clipped rho [rad] */
    int valid;
    double ad[NX_MAX * NX_MAX], bd[NX_MAX];
} ZohEntry;

typedef struct {
    ZohEntry entries[NTAB][ZOH_CACHE];
    int next[NTAB]; /* round-robin replacement */
    double work[7 * (NX_MAX + 1) * (NX_MAX + 1)];
} ModelCache;

#define model_state_valid(m) ((m)->mode >= 0 && (m)->mode < NTAB && (m)->samples >= 0)

#endif
