/* labsuite.cosim compiled step loop (optional engine="c").
 *
 * Runs master steps k0 <= k < k1 of a plan made of primitive operations on the signal bus (see
 * labsuite/cosim/cengine.py, which builds the plan from the blocks' c_ops and FMUBlocks).
 * Discrete ops run in plan order when their block has a sample hit; then the bus is recorded;
 * then (k < n) the FMUs are advanced by calling the FMI functions through their pointers.
 * Returns 0, or the index (1-based) of the failing FMU op with *status and *k_fail set (status =
 * FMI status + 10 * call: 1 set, 2 do step, 3 get, 4 FMI 3 terminateSimulation, with
 * lastSuccessfulTime stored in the op's s).
 */
#include <math.h>
#include <stddef.h>
#include <string.h>
#include <stdbool.h>

enum { OP_COPY = 0, OP_ADD = 1, OP_GEMV = 2, OP_RSUB = 3, OP_CLIP = 4, OP_ROWCOPY = 5, OP_ROWADD = 6,
       OP_GATHER = 7, OP_SUB = 8, OP_ROUND = 9, OP_FMU2 = 10, OP_FMU3 = 11, OP_AXPY = 12, OP_ROWPUT = 13,
       OP_ROWGET_DELAY = 14, OP_FILLROWS = 15 };
enum { WHEN_ALWAYS = 0, WHEN_FIRST = 1, WHEN_LATER = 2 };

typedef int (*set2_t)(void *, const unsigned *, size_t, const double *);
typedef int (*do2_t)(void *, double, double, int);
typedef int (*get2_t)(void *, const unsigned *, size_t, double *);
typedef int (*set3_t)(void *, const unsigned *, size_t, const double *, size_t);
typedef int (*do3_t)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*get3_t)(void *, const unsigned *, size_t, double *, size_t);

typedef struct {
    long kind, period, when, n, m;
    double *a, *b, *c;
    void *inst, *f_set, *f_do, *f_get;
    unsigned *vr_in, *vr_out;
    long n_in, n_out;
    double s;
} op_t;

static void gemv(const double *M, const double *x, double *y, long n, long m) {
    for (long i = 0; i < n; i++) {
        double s = 0.0;
        const double *row = M + i * m;
        for (long j = 0; j < m; j++) s += row[j] * x[j];
        y[i] = s;
    }
}

int labsuite_run(op_t *dops, long nd, op_t *cops, long nc, double *bus, long nbus, double *rec, long k0, long k1,
                 long n, double t0, double dt, long *k_fail, int *status) {
    bool flags[3];
    double last_t;
    for (long k = k0; k < k1; k++) {
        double t = t0 + (double)k * dt;
        for (long i = 0; i < nd; i++) {
            op_t *o = &dops[i];
            if (o->period > 1 && k % o->period) continue;
            if ((o->when == WHEN_FIRST && k != 0) || (o->when == WHEN_LATER && k == 0)) continue;
            long nn = o->n;
            switch (o->kind) {
            case OP_COPY: memcpy(o->c, o->a, (size_t)nn * sizeof(double)); break;
            case OP_ADD: for (long j = 0; j < nn; j++) o->c[j] = o->a[j] + o->b[j]; break;
            case OP_GEMV: gemv(o->a, o->b, o->c, nn, o->m); break;
            case OP_RSUB: for (long j = 0; j < nn; j++) o->c[j] = o->a[j] - o->c[j]; break;
            case OP_CLIP:
                for (long j = 0; j < nn; j++) {
                    double v = o->c[j];
                    if (v < o->a[j]) v = o->a[j];
                    if (v > o->b[j]) v = o->b[j];
                    o->c[j] = v;
                }
                break;
            case OP_ROWCOPY: memcpy(o->c, o->a + (k / o->period) * nn, (size_t)nn * sizeof(double)); break;
            case OP_ROWADD: {
                const double *row = o->a + (k / o->period) * nn;
                for (long j = 0; j < nn; j++) o->c[j] = o->b[j] + row[j];
                break;
            }
            case OP_GATHER: for (long j = 0; j < nn; j++) o->c[j] = bus[o->vr_in[j]]; break;
            case OP_SUB: for (long j = 0; j < nn; j++) o->c[j] = o->a[j] - o->b[j]; break;
            case OP_ROUND: for (long j = 0; j < nn; j++) o->c[j] = o->a[j] * nearbyint(o->b[j] / o->a[j]); break;
            case OP_AXPY: for (long j = 0; j < nn; j++) o->c[j] = o->c[j] + (o->a[j] - o->b[j]) * o->s; break;
            case OP_ROWPUT: /* ring buffer of m rows: row (hit % m) = a */
                memcpy(o->c + ((k / o->period) % o->m) * nn, o->a, (size_t)nn * sizeof(double));
                break;
            case OP_ROWGET_DELAY: { /* c = row (hit - n_out) mod m; zeros before the delay if n_in == 0 */
                long hit = k / o->period, d = o->n_out;
                if (hit >= d || o->n_in)
                    memcpy(o->c, o->a + (((hit - d) % o->m + o->m) % o->m) * nn, (size_t)nn * sizeof(double));
                else
                    memset(o->c, 0, (size_t)nn * sizeof(double));
                break;
            }
            case OP_FILLROWS:
                for (long r = 0; r < o->m; r++) memcpy(o->c + r * nn, o->a, (size_t)nn * sizeof(double));
                break;
            default: break;
            }
        }
        memcpy(rec + k * nbus, bus, (size_t)nbus * sizeof(double));
        if (k == n) break;
        for (long i = 0; i < nc; i++) {
            op_t *o = &cops[i];
            int st = 0, which = 0;
            if (o->kind == OP_GATHER) {
                for (long j = 0; j < o->n; j++) o->c[j] = bus[o->vr_in[j]];
            } else if (o->kind == OP_FMU2) {
                which = 1;
                if (o->n_in && (st = ((set2_t)o->f_set)(o->inst, o->vr_in, (size_t)o->n_in, o->a)) > 1) goto fail;
                which = 2;
                if ((st = ((do2_t)o->f_do)(o->inst, t, dt, 1)) > 1) goto fail;
                which = 3;
                if ((st = ((get2_t)o->f_get)(o->inst, o->vr_out, (size_t)o->n_out, o->c)) > 1) goto fail;
            } else {
                which = 1;
                if (o->n_in && (st = ((set3_t)o->f_set)(o->inst, o->vr_in, (size_t)o->n_in, o->a,
                                                          (size_t)o->n_in)) > 1) goto fail;
                which = 2;
                if ((st = ((do3_t)o->f_do)(o->inst, t, dt, false, &flags[0], &flags[1], &flags[2], &last_t)) > 1)
                    goto fail;
                if (flags[1]) { o->s = last_t; st = 0; which = 4; goto fail; } /* termination requested */
                which = 3;
                if ((st = ((get3_t)o->f_get)(o->inst, o->vr_out, (size_t)o->n_out, o->c, (size_t)o->n_out)) > 1)
                    goto fail;
            }
            continue;
        fail:
            *k_fail = k;
            *status = st + 10 * which;
            return (int)(i + 1);
        }
    }
    return 0;
}
