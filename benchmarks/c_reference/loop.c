/* C reference of the fast engine's fused closed loop, for benchmarks/engines.py.
 *
 * sim-a (section V-A), the proposed law (21) with the adaptive control (10), written
 * straight in C: plant (3) with Tc sgn(q_dot) + B q_dot friction, regressor (12) with
 * the linear basis, filters (13), P1 and Q1 (14), leakage (15), the projection of
 * theta_hat[5] >= theta_min. The same closed-loop state as servolab.data.layout (58 entries:
 * q, q_dot, x2f, Psi_f (6), P1 (36), Q1 (6), Theta_hat (6), e_int) and the same
 * integrator as servolab.engines.fast.integrate: classical RK4 at h = 2e-4 on the grid, with
 *   - 20 sub-steps where |q_dot| < 5e-3 at either end or q_dot changes sign,
 *   - the embedded error estimate and ceil((err/tol)^(1/3)) sub-steps above tol = 1e-4,
 *   - a step that crosses the projection bound split where it crosses,
 * and the same outputs stored at every 1 ms sample: the whole state, the five signals
 * (x_d, q_meas, e1, s, u) and the regressor. It is a speed yardstick, not an engine:
 * the benchmark checks that its Theta_hat(15) matches the fast engine's.
 *
 * Usage: loop [repeats]  -> prints the median and minimum seconds of one 15 s run and
 * Theta_hat(15).  Build: cc -O3 -march=native loop.c -o loop -lm
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define P 6
#define NP 2
#define O_X2F 2
#define O_PF 3
#define O_P1 (O_PF + P)
#define O_Q1 (O_P1 + P * P)
#define O_TH (O_Q1 + P)
#define O_EI (O_TH + P)
#define N (O_EI + 1)
#define NSIG 5

/* sim-a */
static const double J = 0.1, KE = 0.2, KT = 5.0, RA = 5.0, TL = 0.1, TC = 0.07, B = 0.08;
static const double LAMBDA = 50.0, K1 = 50.0, FLOOR_ = 1e-3;
static const double KF = 1e-3, LF = 1.0, KAPPA = 10.0, THMIN = 0.1;
static const double B1 = 100.0, B2 = 1.0, B3 = 1000.0;
static const double GAMMA[P] = {25.0, 5.0, 5.0, 5.0, 10.0, 5.0};
static const double REF_A = 0.1, REF_W = 6.283185307179586;
static const double T_FINAL = 15.0, H = 2e-4, BAND = 5e-3, TOL = 1e-4, BOUND = 1e6;
static const int EVERY = 5, N_SUB = 20, MAX_SPLITS = 3, MAX_SUBSTEPS = 64;

static double sgn(double v) { return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0); }

/* signals at (t, x): fills psi, returns u; sig = (xd, q_meas, e1, s, u) if non-NULL */
static double control(double t, const double *x, double *psi, double *s_out, double *sig) {
    double sn = sin(REF_W * t), cs = cos(REF_W * t);
    double xd = REF_A * sn, xdd = REF_A * REF_W * cs, xddd = -REF_A * REF_W * REF_W * sn;
    double q = x[0], qd = x[1];
    double e1 = q - xd, e2 = qd - xdd, s = LAMBDA * e1 + e2;
    psi[0] = -qd;
    psi[1] = -1.0;
    psi[2] = -(tanh(B1 * qd) - tanh(B2 * qd));
    psi[3] = -tanh(B3 * qd);
    psi[4] = -qd;
    double acc = 0.0;
    for (int i = 0; i < P - 1; i++) acc += x[O_TH + i] * psi[i];
    double th = x[O_TH + P - 1];
    if (fabs(th) < FLOOR_) th = th >= 0.0 ? FLOOR_ : -FLOOR_;
    double u = (-K1 * s - acc - LAMBDA * e2 + xddd) / th;
    psi[P - 1] = u;
    *s_out = s;
    if (sig) { sig[0] = xd; sig[1] = q; sig[2] = e1; sig[3] = s; sig[4] = u; }
    return u;
}

static void rate(double t, const double *x, double *dx) {
    double psi[P], s;
    double u = control(t, x, psi, &s, NULL);
    double qd = x[1];
    dx[0] = qd;
    dx[1] = (KT / RA * u - KT * KE / RA * qd - TL - (TC * sgn(qd) + B * qd)) / J;
    double x2f = x[O_X2F];
    for (int i = 0; i < P; i++) dx[O_PF + i] = (psi[i] - x[O_PF + i]) / KF;
    double y = (qd - x2f) / KF;
    dx[O_X2F] = y;
    const double *pf = x + O_PF, *P1 = x + O_P1, *Q1 = x + O_Q1, *th = x + O_TH;
    for (int i = 0; i < P; i++) {
        dx[O_Q1 + i] = -LF * Q1[i] + pf[i] * y;
        for (int j = 0; j < P; j++) dx[O_P1 + P * i + j] = -LF * P1[P * i + j] + pf[i] * pf[j];
    }
    for (int i = 0; i < P; i++) {
        double h1 = -Q1[i];
        for (int j = 0; j < P; j++) h1 += P1[P * i + j] * th[j];
        dx[O_TH + i] = GAMMA[i] * (psi[i] * s - KAPPA * h1);
    }
    if (th[P - 1] <= THMIN && dx[O_TH + P - 1] < 0.0) dx[O_TH + P - 1] = 0.0;
    dx[O_EI] = 0.0;
}

static double rk4(double t, const double *x, double h, double *xn) {
    double k[4][N], xs[N];
    rate(t, x, k[0]);
    for (int i = 0; i < N; i++) xs[i] = x[i] + 0.5 * h * k[0][i];
    rate(t + 0.5 * h, xs, k[1]);
    for (int i = 0; i < N; i++) xs[i] = x[i] + 0.5 * h * k[1][i];
    rate(t + 0.5 * h, xs, k[2]);
    for (int i = 0; i < N; i++) xs[i] = x[i] + h * k[2][i];
    rate(t + h, xs, k[3]);
    for (int i = 0; i < N; i++) xn[i] = x[i] + h / 6.0 * (k[0][i] + 2 * k[1][i] + 2 * k[2][i] + k[3][i]);
    double err = 0.0;
    for (int i = 0; i < NP + P; i++) {
        int j = i < NP ? i : O_TH + i - NP;
        double e = fabs(k[0][j] - 4 * k[1][j] + 2 * k[2][j] + k[3][j]) / (1.0 + fabs(x[j]));
        if (!(e <= err)) err = e;
    }
    return h / 6.0 * err;
}

static double projected(double t, const double *x, double h, double *xn) {
    double err = rk4(t, x, h, xn);
    const int k = O_TH + P - 1;
    if (xn[k] >= THMIN) return err;
    double xa[N], done = 0.0;
    memcpy(xa, x, sizeof xa);
    for (int it = 0; it < MAX_SPLITS; it++) {
        if (xa[k] <= THMIN) break;
        double part = (h - done) * (xa[k] - THMIN) / (xa[k] - xn[k]);
        rk4(t + done, xa, part, xn);
        if (xn[k] < THMIN) xn[k] = THMIN;
        done += part;
        memcpy(xa, xn, sizeof xa);
        rk4(t + done, xa, h - done, xn);
        if (xn[k] >= THMIN) return err;
    }
    if (xn[k] < THMIN) xn[k] = THMIN;
    return err;
}

/* one 15 s run into X (n_out, N), S (n_out, 5), PSI (n_out, P); returns steps redone */
static long integrate(double *X, double *S, double *PSI) {
    long n_steps = lround(T_FINAL / H), j = 0, redone = 0;
    double x[N], xn[N], xm[N];
    memset(x, 0, sizeof x);
    x[0] = 0.1;
    x[O_TH + P - 1] = 5.0;
    for (long step = 0; step <= n_steps; step++) {
        double t = step * H;
        if (step % EVERY == 0) {
            double s;
            control(t, x, PSI + j * P, &s, S + j * NSIG);
            memcpy(X + j * N, x, sizeof x);
            j++;
        }
        if (step == n_steps) break;
        double err = projected(t, x, H, xn);
        int m = 1;
        if (fabs(x[1]) < BAND || fabs(xn[1]) < BAND || x[1] * xn[1] < 0.0) m = N_SUB;
        if (!(err <= TOL)) {
            redone++;
            int me = MAX_SUBSTEPS;
            if (err < TOL * MAX_SUBSTEPS * MAX_SUBSTEPS * MAX_SUBSTEPS) me = (int)ceil(cbrt(err / TOL));
            if (me > m) m = me;
        }
        if (m > 1) {
            memcpy(xm, x, sizeof x);
            double hs = H / m;
            for (int i = 0; i < m; i++) {
                projected(t + i * hs, xm, hs, xn);
                memcpy(xm, xn, sizeof x);
            }
        }
        for (int i = 0; i < N; i++) {
            x[i] = xn[i];
            if (!isfinite(x[i]) || fabs(x[i]) > BOUND) return -1;
        }
    }
    return redone;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    double d = *(const double *)a - *(const double *)b;
    return (d > 0) - (d < 0);
}

int main(int argc, char **argv) {
    int reps = argc > 1 ? atoi(argv[1]) : 5;
    if (reps < 1 || reps > 1000) { fprintf(stderr, "repeats must be 1..1000\n"); return 2; }
    long n_out = lround(T_FINAL / H) / EVERY + 1;
    double *X = malloc(sizeof(double) * n_out * N), *S = malloc(sizeof(double) * n_out * NSIG);
    double *PSI = malloc(sizeof(double) * n_out * P), *times = malloc(sizeof(double) * reps);
    long redone = 0;
    for (int r = 0; r < reps; r++) {
        double t0 = now();
        redone = integrate(X, S, PSI);
        times[r] = now() - t0;
    }
    qsort(times, reps, sizeof(double), cmp);
    printf("median %.6f min %.6f redone %ld theta", times[reps / 2], times[0], redone);
    for (int i = 0; i < P; i++) printf(" %.12g", X[(n_out - 1) * N + O_TH + i]);
    printf("\n");
    return 0;
}
