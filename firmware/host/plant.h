/* The emulated turntable of the section VI experiments: the same equations and
 * integration as servolab.hardware.emulator.EmulatedPlant (servolab/kernels/plant.py,
 * friction.py, kernels/plant.py zoh_step), in double precision, for the host build and
 * the simavr harness. */
#ifndef SL_PLANT_H
#define SL_PLANT_H
#include <stdint.h>

enum { P_J, P_KE, P_KT, P_RA, P_LA, P_TL, P_TD, P_RIPPLE_A, P_RIPPLE_N, N_PLANT };
enum { F_COULOMB_VISCOUS = 0, F_SMOOTH = 1, F_STRIBECK = 2 };

typedef struct {
    double pp[N_PLANT]; /* J, KE, KT, Ra, La, Tl, Td, ripple amplitude, ripple periods */
    int fcode;          /* friction model (servolab/kernels/friction.py codes) */
    double fp[6];       /* its parameters */
    int armature;       /* 1: full model (1) with La, 3 states; 0: reduced (2)-(3) */
    int substeps;       /* RK4 sub-steps per step */
    double u_limit;     /* the plant sees at most this voltage [V] */
    double q0, qdot0;   /* initial state (home) */
    uint32_t counts_per_rev;
    double x[3];
} plant;

/* The exp-1 plant (servolab.scenarios "exp-1"). */
void plant_exp1(plant *p);
/* Back to the initial state. */
void plant_reset(plant *p);
/* Integrate over dt [s] with volts held. */
void plant_step(plant *p, double volts, double dt);
/* Nearest encoder count of the position. */
int32_t plant_count(const plant *p);
/* Parse "a,b,c" into at most n doubles; returns how many, -1 on a bad number. */
int plant_parse_list(const char *s, double *out, int n);

#endif
