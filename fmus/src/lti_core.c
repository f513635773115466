/*
 * lti_core.c - maths and variable store of the ncs_lti FMU (see lti_core.h).
 *
 * The matrix exponential is the scaling-and-squaring algorithm of
 * N. J. Higham, "The scaling and squaring method for the matrix exponential
 * revisited", SIAM J. Matrix Anal. Appl. 26(4), 2005: diagonal Pade
 * approximants of degree 3, 5, 7, 9 or 13 chosen by the 1-norm thresholds
 * theta_m, which bound the backward error by the unit roundoff.
 */
#include "lti_core.h"

#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAXN (3 * LTI_NX_MAX)

static const char *const fault_names[] = {"none", "error", "discard", "nan", "abort", "get_error", "segv",
                                          "segv_init", "terminate"};

/* ---------------------------------------------------------------- linear algebra
 * All matrices are dense row-major n x n with stride n. */

static void mat_mul(int n, const double *a, const double *b, double *c)
{
    int i, j, k;
    for (i = 0; i < n; i++) {
        double *ci = c + i * n;
        for (j = 0; j < n; j++) ci[j] = 0.0;
        for (k = 0; k < n; k++) {
            const double aik = a[i * n + k];
            const double *bk = b + k * n;
            if (aik == 0.0) continue; /* the block matrices are sparse */
            for (j = 0; j < n; j++) ci[j] += aik * bk[j];
        }
    }
}

static double norm1(int n, const double *a)
{
    double best = 0.0;
    int i, j;
    for (j = 0; j < n; j++) {
        double s = 0.0;
        for (i = 0; i < n; i++) s += fabs(a[i * n + j]);
        if (s > best || s != s) best = s; /* propagate NaN */
    }
    return best;
}

/* Solve P X = Q in place (X overwrites q) by LU with partial pivoting.
 * p is destroyed. Returns -1 if p is numerically singular. */
static int lu_solve(int n, double *p, double *q)
{
    int i, j, k;
    for (k = 0; k < n; k++) {
        int piv = k;
        double big = fabs(p[k * n + k]);
        for (i = k + 1; i < n; i++) {
            if (fabs(p[i * n + k]) > big) {
                big = fabs(p[i * n + k]);
                piv = i;
            }
        }
        if (!(big > 0.0)) return -1;
        if (piv != k) {
            for (j = 0; j < n; j++) {
                double t = p[k * n + j]; p[k * n + j] = p[piv * n + j]; p[piv * n + j] = t;
                t = q[k * n + j]; q[k * n + j] = q[piv * n + j]; q[piv * n + j] = t;
            }
        }
        for (i = k + 1; i < n; i++) {
            const double l = p[i * n + k] / p[k * n + k];
            if (l == 0.0) continue;
            for (j = k + 1; j < n; j++) p[i * n + j] -= l * p[k * n + j];
            for (j = 0; j < n; j++) q[i * n + j] -= l * q[k * n + j];
        }
    }
    for (k = n - 1; k >= 0; k--) { /* back substitution, all columns at once */
        const double d = p[k * n + k];
        for (j = 0; j < n; j++) {
            double s = q[k * n + j];
            for (i = k + 1; i < n; i++) s -= p[k * n + i] * q[i * n + j];
            q[k * n + j] = s / d;
        }
    }
    return 0;
}

/* Pade coefficients b_0..b_m of the [m/m] approximant to exp, Higham 2005 Table 2.3 */
static const double pade3[] = {120., 60., 12., 1.};
static const double pade5[] = {30240., 15120., 3360., 420., 30., 1.};
static const double pade7[] = {17297280., 8648640., 1995840., 277200., 25200., 1512., 56., 1.};
static const double pade9[] = {17643225600., 8821612800., 2075673600., 302702400., 30270240.,
                               2162160., 110880., 3960., 90., 1.};
static const double pade13[] = {64764752532480000., 32382376266240000., 7771770303897600.,
                                1187353796428800., 129060195264000., 10559470521600.,
                                670442572800., 33522128640., 1323241920., 40840800., 960960.,
                                16380., 182., 1.};
/* theta_m: largest ||A||_1 for which degree m meets unit-roundoff backward error */
static const double theta[] = {1.495585217958292e-2, 2.539398330063230e-1,
                               9.504178996162932e-1, 2.097847961257068e0};
static const double theta13 = 5.371920351148152e0;

int lti_expm(int n, const double *a_in, double *e)
{
    static const double *const low[] = {pade3, pade5, pade7, pade9};
    double a[MAXN * MAXN], a2[MAXN * MAXN], a4[MAXN * MAXN], a6[MAXN * MAXN];
    double u[MAXN * MAXN], v[MAXN * MAXN], t[MAXN * MAXN];
    const int nn = n * n;
    const double nrm = norm1(n, a_in);
    int i, k, s = 0;

    if (n <= 0) return 0;
    if (!isfinite(nrm)) return -1;
    memcpy(a, a_in, sizeof(double) * nn);
    mat_mul(n, a, a, a2);

    for (k = 0; k < 4 && nrm > theta[k]; k++) {}
    if (k < 4) {
        /* degree m = 2k+3: U = A sum_j b_{2j+1} A^{2j}, V = sum_j b_{2j} A^{2j} */
        const double *b = low[k];
        const int m = 2 * k + 3;
        int j;
        double *pw = a4; /* current even power A^{2j} */
        memset(u, 0, sizeof(double) * nn);
        memset(v, 0, sizeof(double) * nn);
        for (i = 0; i < n; i++) { u[i * n + i] = b[1]; v[i * n + i] = b[0]; }
        memcpy(pw, a2, sizeof(double) * nn);
        for (j = 2; j <= m; j += 2) {
            for (i = 0; i < nn; i++) { u[i] += b[j + 1] * pw[i]; v[i] += b[j] * pw[i]; }
            if (j + 2 <= m) { mat_mul(n, pw, a2, a6); memcpy(pw, a6, sizeof(double) * nn); }
        }
        mat_mul(n, a, u, t);
        memcpy(u, t, sizeof(double) * nn);
    } else {
        /* s = max(0, ceil(log2(nrm / theta13))), computed exactly via frexp */
        int ex;
        const double f = frexp(nrm / theta13, &ex);
        s = (f == 0.5) ? ex - 1 : ex;
        if (s < 0) s = 0;
        if (s > 0) {
            const double sc = ldexp(1.0, -s);
            for (i = 0; i < nn; i++) a[i] *= sc;
            for (i = 0; i < nn; i++) a2[i] *= sc * sc;
        }
        mat_mul(n, a2, a2, a4);
        mat_mul(n, a2, a4, a6);
        {
            const double *b = pade13;
            for (i = 0; i < nn; i++) t[i] = b[13] * a6[i] + b[11] * a4[i] + b[9] * a2[i];
            mat_mul(n, a6, t, u);
            for (i = 0; i < nn; i++) u[i] += b[7] * a6[i] + b[5] * a4[i] + b[3] * a2[i];
            for (i = 0; i < n; i++) u[i * n + i] += b[1];
            mat_mul(n, a, u, t);
            memcpy(u, t, sizeof(double) * nn);
            for (i = 0; i < nn; i++) t[i] = b[12] * a6[i] + b[10] * a4[i] + b[8] * a2[i];
            mat_mul(n, a6, t, v);
            for (i = 0; i < nn; i++) v[i] += b[6] * a6[i] + b[4] * a4[i] + b[2] * a2[i];
            for (i = 0; i < n; i++) v[i * n + i] += b[0];
        }
    }
    /* r = (V - U)^{-1} (V + U) */
    for (i = 0; i < nn; i++) {
        const double p = v[i] - u[i];
        e[i] = v[i] + u[i];
        t[i] = p;
    }
    if (lu_solve(n, t, e) != 0) return -1;
    for (k = 0; k < s; k++) {
        mat_mul(n, e, e, t);
        memcpy(e, t, sizeof(double) * nn);
    }
    for (i = 0; i < nn; i++)
        if (!isfinite(e[i])) return -1;
    return 0;
}

/* -------------------------------------------------------------- discretization */

/* Return the (E, F1, F2) triple for step h, computing it on a cache miss. */
static const LtiCacheEntry *discretize(LtiModel *m, double h)
{
    const int n = m->nx, N = 3 * n;
    double M[MAXN * MAXN], X[MAXN * MAXN];
    LtiCacheEntry *slot = &m->cache[0];
    int i, j;

    for (i = 0; i < LTI_CACHE_SIZE; i++) {
        LtiCacheEntry *c = &m->cache[i];
        if (c->used && c->h == h) {
            c->used = ++m->clock;
            return c;
        }
        if (c->used < slot->used) slot = c; /* least recently used (or empty) */
    }
    memset(M, 0, sizeof(double) * N * N);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) M[i * N + j] = m->A[i][j] * h;
        M[i * N + n + i] = h;         /* block (1,2) = I h */
        M[(n + i) * N + 2 * n + i] = h; /* block (2,3) = I h */
    }
    if (lti_expm(N, M, X) != 0) return NULL;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            slot->E[i * LTI_NX_MAX + j] = X[i * N + j];
            slot->F1[i * LTI_NX_MAX + j] = X[i * N + n + j];
            slot->F2[i * LTI_NX_MAX + j] = X[i * N + 2 * n + j];
        }
    }
    slot->h = h;
    slot->used = ++m->clock;
    return slot;
}

static double output_y(const LtiModel *m, int i)
{
    double y = 0.0;
    int j;
    for (j = 0; j < m->nx; j++) y += m->C[i][j] * m->s.x[j];
    for (j = 0; j < m->nu; j++) y += m->D[i][j] * m->s.u[j];
    return y;
}

/* ------------------------------------------------------------- variable access */

/* Record a message for the front end's logger and return st. */
static LtiStatus fail(LtiModel *m, LtiStatus st, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(m->msg, sizeof m->msg, fmt, ap);
    va_end(ap);
    return st;
}

void lti_reset(LtiModel *m)
{
    memset(m, 0, sizeof *m);
    m->nx = m->nu = m->ny = m->nw = 1;
    m->fault_time = -1.0;
    m->no_rollback_before = -1.0;
}

/* Locate a matrix/vector element by value reference. */
typedef struct {
    double *p;
    int is_param; /* causality parameter (fixed after initialization) */
    const char *name;
} RealRef;

static RealRef find_real(LtiModel *m, unsigned vr)
{
    RealRef r = {NULL, 0, ""};
#define BLOCK(base, rows, cols, arr, nm)                                             \
    if (vr >= (base) && vr < (base) + (unsigned)((rows) * (cols))) {                \
        const unsigned k = vr - (base);                                             \
        r.p = &(arr)[k / (cols)][k % (cols)]; r.is_param = 1; r.name = nm;         \
        return r;                                                                   \
    }
    BLOCK(LTI_VR_A, LTI_NX_MAX, LTI_NX_MAX, m->A, "A")
    BLOCK(LTI_VR_B, LTI_NX_MAX, LTI_NU_MAX, m->B, "B")
    BLOCK(LTI_VR_BW, LTI_NX_MAX, LTI_NW_MAX, m->Bw, "Bw")
    BLOCK(LTI_VR_C, LTI_NY_MAX, LTI_NX_MAX, m->C, "C")
    BLOCK(LTI_VR_D, LTI_NY_MAX, LTI_NU_MAX, m->D, "D")
#undef BLOCK
    if (vr >= LTI_VR_X0 && vr < LTI_VR_X0 + LTI_NX_MAX) {
        r.p = &m->x0[vr - LTI_VR_X0]; r.is_param = 1; r.name = "x0";
    } else if (vr >= LTI_VR_U && vr < LTI_VR_U + LTI_NU_MAX) {
        r.p = &m->s.u[vr - LTI_VR_U]; r.name = "u";
    } else if (vr >= LTI_VR_W && vr < LTI_VR_W + LTI_NW_MAX) {
        r.p = &m->s.w[vr - LTI_VR_W]; r.name = "w";
    } else if (vr == LTI_VR_FAULT_TIME) {
        r.p = &m->fault_time; r.is_param = 1; r.name = "fault_time";
    }
    return r;
}

LtiStatus lti_get_real(LtiModel *m, unsigned vr, double *value)
{
    const int nan = m->s.nan_outputs == 1;
    RealRef r;
    unsigned k;

    if (m->s.nan_outputs == 2 && vr >= LTI_VR_Y && vr < LTI_VR_X + LTI_NX_MAX)
        return fail(m, LTI_ERROR, "injected fault 'get_error': output value reference %u not available", vr);

    /* before initialization has finished, the state tracks x0 */
    if (!m->s.running) memcpy(m->s.x, m->x0, sizeof m->x0);
    if (vr == LTI_VR_TIME) { *value = m->s.t; return LTI_OK; }
    if (vr >= LTI_VR_Y && vr < LTI_VR_Y + LTI_NY_MAX) {
        k = vr - LTI_VR_Y;
        *value = nan ? NAN : ((int)k < m->ny ? output_y(m, (int)k) : 0.0);
        return LTI_OK;
    }
    if (vr >= LTI_VR_Y_AVG && vr < LTI_VR_Y_AVG + LTI_NY_MAX) {
        k = vr - LTI_VR_Y_AVG;
        if (!m->s.running) *value = (int)k < m->ny ? output_y(m, (int)k) : 0.0;
        else *value = nan ? NAN : m->s.y_avg[k];
        return LTI_OK;
    }
    if (vr >= LTI_VR_X && vr < LTI_VR_X + LTI_NX_MAX) {
        k = vr - LTI_VR_X;
        *value = nan ? NAN : ((int)k < m->nx ? m->s.x[k] : 0.0);
        return LTI_OK;
    }
    r = find_real(m, vr);
    if (!r.p) return fail(m, LTI_ERROR, "unknown Real value reference %u", vr);
    *value = *r.p;
    return LTI_OK;
}

LtiStatus lti_set_real(LtiModel *m, unsigned vr, double value)
{
    RealRef r = find_real(m, vr);
    if (!r.p) return fail(m, LTI_ERROR, "cannot set Real value reference %u (unknown or not settable)", vr);
    if (r.is_param && m->s.running)
        return fail(m, LTI_ERROR, "parameter %s (value reference %u) is fixed after initialization",
                    r.name, vr);
    *r.p = value;
    return LTI_OK;
}

static int *find_int(LtiModel *m, unsigned vr, const char **name, int *lo, int *hi)
{
    switch (vr) {
    case LTI_VR_NX: *name = "nx"; *lo = 0; *hi = LTI_NX_MAX; return &m->nx;
    case LTI_VR_NU: *name = "nu"; *lo = 1; *hi = LTI_NU_MAX; return &m->nu;
    case LTI_VR_NY: *name = "ny"; *lo = 1; *hi = LTI_NY_MAX; return &m->ny;
    case LTI_VR_NW: *name = "nw"; *lo = 0; *hi = LTI_NW_MAX; return &m->nw;
    case LTI_VR_FAULT_KIND: *name = "fault_kind"; *lo = 0; *hi = LTI_FAULT_MAX; return &m->fault_kind;
    default: return NULL;
    }
}

LtiStatus lti_get_int(LtiModel *m, unsigned vr, int *value)
{
    const char *name;
    int lo, hi;
    int *p = find_int(m, vr, &name, &lo, &hi);
    if (!p) return fail(m, LTI_ERROR, "unknown Integer value reference %u", vr);
    *value = *p;
    return LTI_OK;
}

LtiStatus lti_set_int(LtiModel *m, unsigned vr, int value)
{
    const char *name;
    int lo, hi;
    int *p = find_int(m, vr, &name, &lo, &hi);
    if (!p) return fail(m, LTI_ERROR, "unknown Integer value reference %u", vr);
    if (m->s.running)
        return fail(m, LTI_ERROR, "parameter %s is fixed after initialization", name);
    if (value < lo || value > hi)
        return fail(m, LTI_ERROR, "parameter %s = %d is out of range %d..%d", name, value, lo, hi);
    *p = value;
    return LTI_OK;
}

LtiStatus lti_exit_init(LtiModel *m)
{
    const char *name;
    int lo, hi, i;
    static const unsigned vrs[] = {LTI_VR_NX, LTI_VR_NU, LTI_VR_NY, LTI_VR_NW, LTI_VR_FAULT_KIND};
    for (i = 0; i < 5; i++) { /* defensive: setters already range-check */
        const int v = *find_int(m, vrs[i], &name, &lo, &hi);
        if (v < lo || v > hi)
            return fail(m, LTI_ERROR, "parameter %s = %d is out of range %d..%d", name, v, lo, hi);
    }
    if (m->fault_kind == LTI_FAULT_SEGV_INIT) {
        fprintf(stderr, "ncs_lti: injected fault 'segv_init' at the end of initialization\n");
        fflush(stderr);
        raise(SIGSEGV);
        abort();
    }
    memcpy(m->s.x, m->x0, sizeof m->x0);
    for (i = 0; i < LTI_NY_MAX; i++) m->s.y_avg[i] = i < m->ny ? output_y(m, i) : 0.0;
    memset(m->cache, 0, sizeof m->cache); /* A is frozen from now on */
    m->s.running = 1;
    return LTI_OK;
}

/* ------------------------------------------------------------------ stepping */

/* relative tolerance for comparing times that are sums of step sizes */
#define TIME_RTOL 1e-9

void lti_promise_no_rollback(LtiModel *m, double t)
{
    if (t > m->no_rollback_before) m->no_rollback_before = t;
}

LtiStatus lti_do_step(LtiModel *m, double t_start, double h)
{
    double g[LTI_NX_MAX], xi[LTI_NX_MAX], xn[LTI_NX_MAX];
    const int n = m->nx;
    int i, j;

    if (!m->s.running)
        return fail(m, LTI_ERROR, "doStep called before initialization finished");
    if (!(h > 0.0) || !isfinite(h))
        return fail(m, LTI_ERROR, "communication step size h=%g must be positive and finite", h);
    /* Adopt the master's clock when it agrees with ours up to rounding: no drift
     * between the two sums of h, and fault_time acts on the master's time. */
    if (!(fabs(t_start - m->s.t) <= TIME_RTOL * (1.0 + fabs(m->s.t))))
        return fail(m, LTI_ERROR, "doStep at currentCommunicationPoint=%.17g but the FMU is at t=%.17g",
                    t_start, m->s.t);
    m->s.t = t_start;
    if (m->fault_kind != LTI_FAULT_NONE && m->fault_time >= 0.0 &&
        m->s.t >= m->fault_time - TIME_RTOL * (1.0 + m->fault_time)) {
        fail(m, LTI_OK, "injected fault '%s' at t=%.17g (fault_time=%.17g)",
             fault_names[m->fault_kind], m->s.t, m->fault_time);
        switch (m->fault_kind) {
        case LTI_FAULT_ERROR: return LTI_ERROR;
        case LTI_FAULT_DISCARD: return LTI_DISCARD;
        case LTI_FAULT_ABORT: fprintf(stderr, "ncs_lti: %s\n", m->msg); fflush(stderr); abort();
        case LTI_FAULT_SEGV: fprintf(stderr, "ncs_lti: %s\n", m->msg); fflush(stderr); raise(SIGSEGV); abort();
        case LTI_FAULT_GET_ERROR: m->s.nan_outputs = 2; break; /* step normally, outputs fail */
        case LTI_FAULT_SEGV_INIT: break;
        case LTI_FAULT_TERMINATE: m->terminated = 1; return LTI_DISCARD;
        default: m->s.nan_outputs = 1; break; /* LTI_FAULT_NAN: step normally */
        }
    }
    if (n > 0) {
        const LtiCacheEntry *c = discretize(m, h);
        if (!c) {
            return fail(m, LTI_ERROR,
                        "matrix exponential failed for h=%.17g (overflow or non-finite A)", h);
        }
        for (i = 0; i < n; i++) {
            double gi = 0.0;
            for (j = 0; j < m->nu; j++) gi += m->B[i][j] * m->s.u[j];
            for (j = 0; j < m->nw; j++) gi += m->Bw[i][j] * m->s.w[j];
            g[i] = gi;
        }
        for (i = 0; i < n; i++) {
            double a = 0.0, b = 0.0;
            for (j = 0; j < n; j++) {
                const int k = i * LTI_NX_MAX + j;
                a += c->E[k] * m->s.x[j] + c->F1[k] * g[j];
                b += c->F1[k] * m->s.x[j] + c->F2[k] * g[j];
            }
            xn[i] = a;
            xi[i] = b;
        }
    }
    for (i = 0; i < m->ny; i++) {
        double y = 0.0;
        for (j = 0; j < n; j++) y += m->C[i][j] * xi[j];
        y /= h;
        for (j = 0; j < m->nu; j++) y += m->D[i][j] * m->s.u[j];
        m->s.y_avg[i] = y;
    }
    if (n > 0) memcpy(m->s.x, xn, sizeof(double) * n);
    m->s.t += h;
    return LTI_OK;
}

/* ------------------------------------------------------------------- snapshots */

#define SNAP_MAGIC 0x4E49544CUL /* reads "LTIN" in a little-endian dump */
#define SNAP_VERSION 1UL

typedef struct {
    unsigned long magic, version, size;
    int nx, nu, ny, nw;
    LtiState s;
} Snapshot;

size_t lti_snapshot_size(void) { return sizeof(Snapshot); }

void lti_snapshot(const LtiModel *m, void *buf)
{
    Snapshot snap;
    memset(&snap, 0, sizeof snap); /* deterministic padding bytes */
    snap.magic = SNAP_MAGIC;
    snap.version = SNAP_VERSION;
    snap.size = sizeof(Snapshot);
    snap.nx = m->nx; snap.nu = m->nu; snap.ny = m->ny; snap.nw = m->nw;
    snap.s = m->s;
    if (!m->s.running) memcpy(snap.s.x, m->x0, sizeof m->x0);
    memcpy(buf, &snap, sizeof snap);
}

LtiStatus lti_check_snapshot(LtiModel *m, const void *buf, size_t size)
{
    Snapshot snap;
    if (!buf || size != sizeof(Snapshot))
        return fail(m, LTI_ERROR, "FMU state has size %lu, expected %lu",
                    (unsigned long)size, (unsigned long)sizeof(Snapshot));
    memcpy(&snap, buf, sizeof snap); /* buf may be unaligned */
    if (snap.magic != SNAP_MAGIC || snap.version != SNAP_VERSION || snap.size != sizeof(Snapshot))
        return fail(m, LTI_ERROR, "FMU state is not an ncs_lti state of this version");
    if (snap.nx != m->nx || snap.nu != m->nu || snap.ny != m->ny || snap.nw != m->nw)
        return fail(m, LTI_ERROR, "FMU state was saved with other dimensions (nx=%d nu=%d ny=%d nw=%d)",
                    snap.nx, snap.nu, snap.ny, snap.nw);
    return LTI_OK;
}

LtiStatus lti_restore(LtiModel *m, const void *buf, size_t size)
{
    Snapshot snap;
    const LtiStatus st = lti_check_snapshot(m, buf, size);
    if (st != LTI_OK) return st;
    memcpy(&snap, buf, sizeof snap);
    if (m->no_rollback_before >= 0.0 && snap.s.t < m->no_rollback_before - TIME_RTOL * (1.0 + m->no_rollback_before))
        return fail(m, LTI_ERROR, "FMU state of t=%.17g restored after doStep promised noSetFMUStatePriorToCurrentPoint "
                    "at t=%.17g", snap.s.t, m->no_rollback_before);
    /* the (E, F1, F2) cache is only valid while A is frozen */
    if (snap.s.running != m->s.running) memset(m->cache, 0, sizeof m->cache);
    m->s = snap.s;
    return LTI_OK;
}
