/* State of the MagLev plant FMU (maglev_plant.c). */
#ifndef MAGLEV_PLANT_H
#define MAGLEV_PLANT_H

typedef struct {
    double theta; /* [rad] */
    double omega; /* [rad/s] */
} ModelState;

typedef struct {
    int unused;
} ModelCache;

#define model_state_valid(m) 1

#endif
