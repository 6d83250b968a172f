#include "plant.h"

#include <math.h>
#include <stdlib.h>

void plant_exp1(plant *p)
{
    static const double pp[N_PLANT] = {0.1, 0.2, 5.0, 5.0, 0.0, 0.1, 0.0, 0.01, 8.0};
    static const double fp[6] = {0.07, 0.1, 0.05, 0.08, 0.0, 0.0};
    int i;
    for (i = 0; i < N_PLANT; i++)
        p->pp[i] = pp[i];
    for (i = 0; i < 6; i++)
        p->fp[i] = fp[i];
    p->fcode = F_STRIBECK;
    p->armature = 0;
    p->substeps = 10;
    p->u_limit = 10.0;
    p->q0 = p->qdot0 = 0.0;
    p->counts_per_rev = 10000;
    plant_reset(p);
}

void plant_reset(plant *p)
{
    p->x[0] = p->q0;
    p->x[1] = p->qdot0;
    p->x[2] = 0.0;
}

static double signum(double v, double width)
{
    if (width > 0.0)
        return tanh(v / width);
    if (v > 0.0)
        return 1.0;
    if (v < 0.0)
        return -1.0;
    return 0.0;
}

static double friction(const plant *p, double v)
{
    const double *f = p->fp;
    if (p->fcode == F_COULOMB_VISCOUS)
        return f[0] * signum(v, f[2]) + f[1] * v;
    if (p->fcode == F_SMOOTH)
        return f[0] * (tanh(f[3] * v) - tanh(f[4] * v)) + f[1] * tanh(f[5] * v) + f[2] * v;
    {
        double r = v / f[2];
        return (f[0] + (f[1] - f[0]) * exp(-r * r)) * signum(v, f[4]) + f[3] * v;
    }
}

/* Written operation by operation as the Python kernels, for the same doubles. */
static void rate(const plant *p, const double *x, double u, double *out)
{
    const double *pp = p->pp;
    double tf = friction(p, x[1]);
    double f = pp[P_RIPPLE_A] * sin(pp[P_RIPPLE_N] * x[0]);
    if (p->armature) {
        double qddot = (pp[P_KT] * x[2] - f - tf - pp[P_TL] - pp[P_TD]) / pp[P_J];
        out[0] = x[1];
        out[1] = qddot;
        out[2] = (u - pp[P_KE] * x[1] - pp[P_RA] * x[2]) / pp[P_LA];
    } else {
        double k1 = pp[P_KT] / pp[P_RA];
        double k2 = pp[P_KT] * pp[P_KE] / pp[P_RA];
        out[0] = x[1];
        out[1] = (k1 * u - k2 * x[1] - f - pp[P_TL] - pp[P_TD] - tf) / pp[P_J];
    }
}

void plant_step(plant *p, double volts, double dt)
{
    int n = p->armature ? 3 : 2, s, i;
    double u = volts > p->u_limit ? p->u_limit : volts;
    double h = dt / p->substeps, k1[3], k2[3], k3[3], k4[3], xs[3];
    if (u < -p->u_limit)
        u = -p->u_limit;
    for (s = 0; s < p->substeps; s++) {
        rate(p, p->x, u, k1);
        for (i = 0; i < n; i++)
            xs[i] = p->x[i] + 0.5 * h * k1[i];
        rate(p, xs, u, k2);
        for (i = 0; i < n; i++)
            xs[i] = p->x[i] + 0.5 * h * k2[i];
        rate(p, xs, u, k3);
        for (i = 0; i < n; i++)
            xs[i] = p->x[i] + h * k3[i];
        rate(p, xs, u, k4);
        for (i = 0; i < n; i++)
            p->x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

int32_t plant_count(const plant *p)
{
    double res = 2.0 * 3.141592653589793 / (double)p->counts_per_rev;
    return (int32_t)floor(p->x[0] / res + 0.5);
}

int plant_parse_list(const char *s, double *out, int n)
{
    int k = 0;
    while (*s) {
        char *end;
        double v = strtod(s, &end);
        if (end == s || k == n || !isfinite(v))
            return -1;
        out[k++] = v;
        s = end;
        if (*s == ',')
            s++;
        else if (*s)
            return -1;
    }
    return k;
}
