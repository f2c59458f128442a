/* State of the slew reference FMU (maglev_reference.c): none besides the time. */
#ifndef MAGLEV_REFERENCE_H
#define MAGLEV_REFERENCE_H

typedef struct {
    int unused;
} ModelState;

typedef struct {
    int unused;
} ModelCache;

#define model_state_valid(m) 1

#endif
