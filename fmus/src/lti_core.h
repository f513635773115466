/*
 * lti_core.h - FMI-independent core of the ncs_lti co-simulation FMU.
 *
 * Continuous LTI plant with zero-order-held inputs u and disturbances w:
 *
 *     x' = A x + B u + Bw w,        y = C x + D u
 *
 * lti_do_step(h) integrates exactly over [t, t+h] with u, w held constant,
 * using one matrix exponential of the 3n x 3n block matrix
 *
 *     M = [[A, I, 0], [0, 0, I], [0, 0, 0]] * h
 *     expm(M) = [[E, F1, F2], [0, I, hI], [0, 0, I]]
 *     E = e^{Ah},  F1 = int_0^h e^{As} ds,  F2 = int_0^h (h-s) e^{As} ds
 *
 * With g = B u + Bw w:
 *     x(t+h)            = E x + F1 g
 *     int_t^{t+h} x ds  = F1 x + F2 g
 *     y_avg             = C (F1 x + F2 g) / h + D u   (step-averaged output)
 *
 * The value-reference layout below is the single source of truth: the
 * Python builder parses these #defines to generate modelDescription.xml.
 */
#ifndef LTI_CORE_H
#define LTI_CORE_H

#include <stddef.h>

#define LTI_NX_MAX 8
#define LTI_NU_MAX 4
#define LTI_NW_MAX 4
#define LTI_NY_MAX 4
#define LTI_CACHE_SIZE 16

/* Value references (unique across all types, as FMI 3 requires).
 * Matrix entry M[i,j] (1-based) has VR = LTI_VR_M + (i-1)*cols + (j-1),
 * with cols the maximal column count of M. */
#define LTI_VR_TIME       0
#define LTI_VR_NX         1
#define LTI_VR_NU         2
#define LTI_VR_NY         3
#define LTI_VR_NW         4
#define LTI_VR_FAULT_KIND 5
#define LTI_VR_FAULT_TIME 6
#define LTI_VR_A        100 /* NX_MAX x NX_MAX */
#define LTI_VR_B        200 /* NX_MAX x NU_MAX */
#define LTI_VR_BW       300 /* NX_MAX x NW_MAX */
#define LTI_VR_C        400 /* NY_MAX x NX_MAX */
#define LTI_VR_D        500 /* NY_MAX x NU_MAX */
#define LTI_VR_X0       600 /* NX_MAX */
#define LTI_VR_U        700 /* NU_MAX */
#define LTI_VR_W        710 /* NW_MAX */
#define LTI_VR_Y        720 /* NY_MAX */
#define LTI_VR_Y_AVG    730 /* NY_MAX */
#define LTI_VR_X        740 /* NX_MAX */

typedef enum {
    LTI_OK = 0,
    LTI_WARNING,
    LTI_DISCARD,
    LTI_ERROR,
    LTI_FATAL
} LtiStatus;

/* fault_kind values, applied at every doStep whose start time >= fault_time
 * (up to a relative 1e-9, absorbing rounding in summed step sizes); a
 * negative fault_time means never */
enum {
    LTI_FAULT_NONE = 0,
    LTI_FAULT_ERROR = 1,   /* doStep returns error */
    LTI_FAULT_DISCARD = 2, /* doStep returns discard, time does not advance */
    LTI_FAULT_NAN = 3,     /* step succeeds, outputs read NaN from then on */
    LTI_FAULT_ABORT = 4,   /* abort() the process (SIGABRT) */
    LTI_FAULT_GET_ERROR = 5, /* step succeeds, getting an output returns error from then on */
    LTI_FAULT_SEGV = 6,    /* raise SIGSEGV (the process dies as on a bad memory access) */
    LTI_FAULT_SEGV_INIT = 7, /* raise SIGSEGV when initialization ends (fault_time unused) */
    LTI_FAULT_TERMINATE = 8  /* doStep asks the master to terminate the simulation */
};
#define LTI_FAULT_MAX LTI_FAULT_TERMINATE

/* Everything that changes during a run: this is the saved FMU state. */
typedef struct {
    double t;
    double x[LTI_NX_MAX];
    double u[LTI_NU_MAX];
    double w[LTI_NW_MAX];
    double y_avg[LTI_NY_MAX];
    int nan_outputs; /* latched by LTI_FAULT_NAN (1) or LTI_FAULT_GET_ERROR (2) */
    int running;     /* initialization finished: parameters are frozen */
} LtiState;

typedef struct {
    double h;
    unsigned long used; /* LRU stamp, 0 = empty slot */
    double E[LTI_NX_MAX * LTI_NX_MAX];
    double F1[LTI_NX_MAX * LTI_NX_MAX];
    double F2[LTI_NX_MAX * LTI_NX_MAX];
} LtiCacheEntry;

typedef struct {
    int nx, nu, ny, nw, fault_kind;
    double fault_time;
    int terminated;            /* LTI_FAULT_TERMINATE fired: the FMU asks the master to stop */
    double no_rollback_before; /* doStep promised no fmiSetFMUState before this time (-1: none) */
    double A[LTI_NX_MAX][LTI_NX_MAX];
    double B[LTI_NX_MAX][LTI_NU_MAX];
    double Bw[LTI_NX_MAX][LTI_NW_MAX];
    double C[LTI_NY_MAX][LTI_NX_MAX];
    double D[LTI_NY_MAX][LTI_NU_MAX];
    double x0[LTI_NX_MAX];
    LtiState s;
    LtiCacheEntry cache[LTI_CACHE_SIZE];
    unsigned long clock;
    char msg[256]; /* message of the last non-OK status, for the front end */
} LtiModel;

/* Reset to start values (all parameters as in modelDescription.xml). */
void lti_reset(LtiModel *m);

LtiStatus lti_get_real(LtiModel *m, unsigned vr, double *value);
LtiStatus lti_set_real(LtiModel *m, unsigned vr, double value);
LtiStatus lti_get_int(LtiModel *m, unsigned vr, int *value);
LtiStatus lti_set_int(LtiModel *m, unsigned vr, int value);

/* Validate parameters, set x = x0, freeze parameters and y_avg = y. */
LtiStatus lti_exit_init(LtiModel *m);

/* Advance from t_start (the master's communication point, which must equal
 * the FMU's time up to a relative 1e-9) by h > 0 (exact ZOH integration). */
LtiStatus lti_do_step(LtiModel *m, double t_start, double h);
/* doStep's noSetFMUStatePriorToCurrentPoint: no state from before t will be restored */
void lti_promise_no_rollback(LtiModel *m, double t);

/* FMU state snapshots: a flat, self-describing byte blob (serializable). */
size_t lti_snapshot_size(void);
void lti_snapshot(const LtiModel *m, void *buf);
LtiStatus lti_check_snapshot(LtiModel *m, const void *buf, size_t size);
LtiStatus lti_restore(LtiModel *m, const void *buf, size_t size);

/* e = expm(a) for the n x n row-major matrix a (n <= 3*LTI_NX_MAX), by
 * scaling and squaring with Pade approximants (Higham 2005). Returns 0 on
 * success, -1 on non-finite input/result or a singular Pade denominator.
 * Internal: hidden from the FMU's exported symbols. */
int lti_expm(int n, const double *a, double *e);

#endif
