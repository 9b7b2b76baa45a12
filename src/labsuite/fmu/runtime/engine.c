/*
 * engine.c - labsuite's model engine shared by the FMI 2 and FMI 3 adapters.
 *
 * Co-simulation integrator: 2-stage Radau IIA (order 3, L-stable, stiffly accurate) with the
 * analytic Jacobian df/dx and simplified Newton iterations on the 2n stage equations
 *     Z_i = h sum_j a_ij f(x + Z_j, u, p),   x_next = x + Z_2,
 * internal step h_int = H / ceil(H / LS_H_MAX_S) for a communication step H. Inputs are held
 * constant over the communication step (zero-order hold). If the Newton iteration does not
 * converge (with the cached Newton matrix and extrapolated stage values, then with a fresh
 * Jacobian), the step is halved (up to LS_MAX_HALVINGS times) before an error is returned.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "engine.h"

#define LS_MAX_NEWTON 10
#define LS_MAX_HALVINGS 12
#define LS_NEWTON_TOL 1e-10

static const double RADAU_A[2][2] = {{5.0 / 12.0, -1.0 / 12.0}, {3.0 / 4.0, 1.0 / 4.0}};

const char *ls_vr_name(unsigned vr) {
    static const char *time_name = "time";
    if (vr == LS_VR_TIME) return time_name;
    if (vr >= LS_VR_X0 && vr < LS_VR_X0 + LS_NX) return ls_state_names[vr - LS_VR_X0];
    if (vr >= LS_VR_DX0 && vr < LS_VR_DX0 + LS_NX) return ls_state_names[vr - LS_VR_DX0];
    if (vr >= LS_VR_U0 && vr < LS_VR_U0 + LS_NU) return ls_input_names[vr - LS_VR_U0];
    if (vr >= LS_VR_P0 && vr < LS_VR_P0 + LS_NP) return ls_param_names[vr - LS_VR_P0];
    if (vr >= LS_VR_Y0 && vr < LS_VR_END) return ls_output_names[ls_computed_output[vr - LS_VR_Y0]];
    return "?";
}

static const char *mode_name(int mode) {
    switch (mode) {
    case LS_INSTANTIATED: return "Instantiated";
    case LS_INIT: return "Initialization Mode";
    case LS_EVENT: return "Event Mode";
    case LS_CONT: return "Continuous-Time Mode";
    case LS_STEP: return "Step Mode";
    case LS_TERMINATED: return "Terminated";
    case LS_ERROR_MODE: return "Error";
    case LS_FATAL_MODE: return "Fatal";
    default: return "unknown";
    }
}

void ls_log(ls_instance *inst, ls_status status, const char *category, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!inst || !inst->log) return;
    if (status == LS_OK && !inst->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    inst->log(inst, status, category, buf);
}

int ls_valid(const ls_instance *inst) { return inst != NULL && inst->magic == LS_MAGIC; }

int ls_allowed(ls_instance *inst, const char *function, int modes) {
    if (!ls_valid(inst)) return 0;
    if (inst->mode & modes) return 1;
    ls_log(inst, LS_ERROR, "logStatusError", "%s: not allowed in %s (instance '%s')", function,
           mode_name(inst->mode), inst->name);
    return 0;
}

static void load_start_values(ls_instance *inst) {
    memcpy(inst->x, ls_x_start, sizeof inst->x);
    memcpy(inst->u, ls_u_start, sizeof inst->u);
    memcpy(inst->p, ls_p_start, sizeof inst->p);
    inst->time = 0.0;
    inst->start_time = 0.0;
    inst->stop_time = 0.0;
    inst->stop_time_defined = 0;
    inst->xdot_valid = 0;
    inst->M_valid = 0;
    inst->Z_valid = 0;
    inst->n_steps = inst->n_substeps = inst->n_jacobians = inst->n_f_evals = 0;
}

ls_instance *ls_instantiate(int fmi_version, ls_kind kind, const char *name, const char *token,
                            ls_log_fn log, void *env, const void *callbacks, ls_alloc_fn alloc,
                            ls_free_fn release, int logging_on, ls_status *status) {
    ls_instance *inst;
    size_t len;
    *status = LS_ERROR;
    if (!alloc) alloc = calloc;
    if (!release) release = free;
    inst = (ls_instance *)alloc(1, sizeof(ls_instance));
    if (!inst) return NULL;
    memset(inst, 0, sizeof *inst);
    inst->magic = LS_MAGIC;
    inst->fmi_version = fmi_version;
    inst->kind = kind;
    inst->log = log;
    inst->env = env;
    inst->callbacks = callbacks;
    inst->alloc = alloc;
    inst->release = release;
    inst->logging_on = logging_on;
    if (!name) name = "";
    len = strlen(name) + 1;
    inst->name = (char *)alloc(len, 1);
    if (!inst->name) {
        release(inst);
        return NULL;
    }
    memcpy(inst->name, name, len);
    if (!token || strcmp(token, LS_INSTANTIATION_TOKEN) != 0) {
        ls_log(inst, LS_ERROR, "logStatusError",
               "instantiate: wrong GUID/instantiation token '%s' (this FMU is %s, expected '%s')",
               token ? token : "(null)", LS_MODEL_IDENTIFIER, LS_INSTANTIATION_TOKEN);
        ls_free(inst);
        return NULL;
    }
    load_start_values(inst);
    inst->mode = LS_INSTANTIATED;
    ls_log(inst, LS_OK, "logCalls", "instantiated %s (%s) as '%s'", LS_MODEL_IDENTIFIER,
           kind == LS_CO_SIMULATION ? "CoSimulation" : "ModelExchange", inst->name);
    *status = LS_OK;
    return inst;
}

void ls_free(ls_instance *inst) {
    ls_free_fn release;
    if (!ls_valid(inst)) return;
    release = inst->release;
    inst->magic = 0;
    if (inst->name) release(inst->name);
    release(inst);
}

void ls_reset(ls_instance *inst) {
    load_start_values(inst);
    inst->mode = LS_INSTANTIATED;
}

/* ---------------------------------------------------------------------------------------- */
/* get / set                                                                                */
/* ---------------------------------------------------------------------------------------- */

ls_status ls_compute_derivatives(ls_instance *inst) {
    int i;
    if (inst->xdot_valid) return LS_OK;
    if (ls_eval_f(inst->x, inst->u, inst->p, inst->xdot) != 0) {
        ls_log(inst, LS_ERROR, "logStatusError", "evaluation of f(x, u, p) failed at t = %.17g s", inst->time);
        return LS_ERROR;
    }
    inst->n_f_evals++;
    for (i = 0; i < LS_NX; i++) {
        if (!isfinite(inst->xdot[i])) {
            ls_log(inst, LS_ERROR, "logStatusError", "der(%s) is not finite (%g) at t = %.17g s",
                   ls_state_names[i], inst->xdot[i], inst->time);
            return LS_ERROR;
        }
    }
    inst->xdot_valid = 1;
    return LS_OK;
}

ls_status ls_get_real(ls_instance *inst, const unsigned *vr, size_t n, double *value) {
    size_t k;
    int need_xdot = 0, need_y = 0;
    double y[LS_NY];
    if (n > 0 && (!vr || !value)) {
        ls_log(inst, LS_ERROR, "logStatusError", "get: null value-reference or value array");
        return LS_ERROR;
    }
    for (k = 0; k < n; k++) {
        if (vr[k] >= LS_VR_END) {
            ls_log(inst, LS_ERROR, "logStatusError", "get: unknown value reference %u (valid: 0..%u)", vr[k],
                   (unsigned)(LS_VR_END - 1));
            return LS_ERROR;
        }
        if (vr[k] >= LS_VR_DX0 && vr[k] < LS_VR_DX0 + LS_NX) need_xdot = 1;
        if (vr[k] >= LS_VR_Y0) need_y = 1;
    }
    if (need_xdot && ls_compute_derivatives(inst) != LS_OK) return LS_ERROR;
    if (need_y && ls_eval_h(inst->x, inst->u, inst->p, y) != 0) {
        ls_log(inst, LS_ERROR, "logStatusError", "get: evaluation of the outputs h(x, u, p) failed");
        return LS_ERROR;
    }
    for (k = 0; k < n; k++) {
        unsigned r = vr[k];
        if (r == LS_VR_TIME) value[k] = inst->time;
        else if (r < LS_VR_DX0) value[k] = inst->x[r - LS_VR_X0];
        else if (r < LS_VR_U0) value[k] = inst->xdot[r - LS_VR_DX0];
        else if (r < LS_VR_P0) value[k] = inst->u[r - LS_VR_U0];
        else if (r < LS_VR_Y0) value[k] = inst->p[r - LS_VR_P0];
        else value[k] = y[ls_computed_output[r - LS_VR_Y0]];
    }
    return LS_OK;
}

ls_status ls_set_real(ls_instance *inst, const unsigned *vr, size_t n, const double *value) {
    size_t k;
    int before_init = inst->mode & (LS_INSTANTIATED | LS_INIT);
    if (n > 0 && (!vr || !value)) {
        ls_log(inst, LS_ERROR, "logStatusError", "set: null value-reference or value array");
        return LS_ERROR;
    }
    /* Check everything first: a rejected call changes nothing. */
    for (k = 0; k < n; k++) {
        unsigned r = vr[k];
        double v = value[k];
        if (r >= LS_VR_END) {
            ls_log(inst, LS_ERROR, "logStatusError", "set: unknown value reference %u (valid: 0..%u)", r,
                   (unsigned)(LS_VR_END - 1));
            return LS_ERROR;
        }
        if (r == LS_VR_TIME || (r >= LS_VR_DX0 && r < LS_VR_U0)) {
            ls_log(inst, LS_ERROR, "logStatusError", "set: '%s%s%s' (value reference %u) is %s and cannot be set",
                   r == LS_VR_TIME ? "" : "der(", ls_vr_name(r), r == LS_VR_TIME ? "" : ")", r,
                   r == LS_VR_TIME ? "the independent variable" : "a calculated derivative");
            return LS_ERROR;
        }
        if (r >= LS_VR_Y0) {
            ls_log(inst, LS_ERROR, "logStatusError",
                   "set: '%s' (value reference %u) is a calculated output and cannot be set", ls_vr_name(r), r);
            return LS_ERROR;
        }
        if (!isfinite(v)) {
            ls_log(inst, LS_ERROR, "logStatusError", "set: '%s' (value reference %u) = %g rejected: not a finite number",
                   ls_vr_name(r), r, v);
            return LS_ERROR;
        }
        if (r < LS_VR_DX0 && !before_init) {
            ls_log(inst, LS_ERROR, "logStatusError",
                   "set: state '%s' (value reference %u) can only be set before the end of initialization%s",
                   ls_vr_name(r), r,
                   inst->kind == LS_MODEL_EXCHANGE ? " (use SetContinuousStates)" : "");
            return LS_ERROR;
        }
        if (r >= LS_VR_P0) {
            unsigned i = r - LS_VR_P0;
            if (!before_init && !ls_p_tunable[i]) {
                ls_log(inst, LS_ERROR, "logStatusError",
                       "set: parameter '%s' (value reference %u) is fixed: it cannot be changed after "
                       "initialization (only tunable parameters can)", ls_param_names[i], r);
                return LS_ERROR;
            }
            if (!before_init && inst->mode == LS_CONT) {
                ls_log(inst, LS_ERROR, "logStatusError",
                       "set: tunable parameter '%s' can only be changed in Event Mode or between steps, "
                       "not in Continuous-Time Mode", ls_param_names[i]);
                return LS_ERROR;
            }
            if (ls_p_positive[i] && !(v > 0.0)) {
                ls_log(inst, LS_ERROR, "logStatusError", "set: parameter '%s' = %g rejected: it must be > 0",
                       ls_param_names[i], v);
                return LS_ERROR;
            }
        }
    }
    for (k = 0; k < n; k++) {
        unsigned r = vr[k];
        if (r < LS_VR_DX0) {
            inst->x[r - LS_VR_X0] = value[k];
            inst->Z_valid = 0;
        } else if (r < LS_VR_P0) {
            inst->u[r - LS_VR_U0] = value[k]; /* the Newton iteration absorbs input changes */
        } else {
            inst->p[r - LS_VR_P0] = value[k];
            inst->M_valid = 0;
            inst->Z_valid = 0;
        }
        ls_log(inst, LS_OK, "logCalls", "set %s = %.17g", ls_vr_name(r), value[k]);
    }
    if (n > 0) inst->xdot_valid = 0;
    return LS_OK;
}

ls_status ls_set_states(ls_instance *inst, const double *x, size_t n) {
    size_t i;
    if (n != LS_NX || !x) {
        ls_log(inst, LS_ERROR, "logStatusError", "SetContinuousStates: expected %d states, got %zu", LS_NX, n);
        return LS_ERROR;
    }
    for (i = 0; i < n; i++) {
        if (!isfinite(x[i])) {
            ls_log(inst, LS_ERROR, "logStatusError", "SetContinuousStates: state '%s' = %g is not finite",
                   ls_state_names[i], x[i]);
            return LS_ERROR;
        }
    }
    memcpy(inst->x, x, sizeof inst->x);
    inst->xdot_valid = 0;
    inst->Z_valid = 0;
    return LS_OK;
}

ls_status ls_set_time(ls_instance *inst, double t) {
    if (!isfinite(t)) {
        ls_log(inst, LS_ERROR, "logStatusError", "SetTime: time %g is not finite", t);
        return LS_ERROR;
    }
    inst->time = t;
    inst->xdot_valid = 0;
    return LS_OK;
}

/* ---------------------------------------------------------------------------------------- */
/* Radau IIA co-simulation integrator                                                        */
/* ---------------------------------------------------------------------------------------- */

/* LU factorization with partial pivoting of the row-major LS_NZ x LS_NZ matrix M. */
static int lu_factor(double *M, int *piv) {
    int i, j, k, n = LS_NZ;
    for (k = 0; k < n; k++) {
        int p = k;
        double best = fabs(M[k * n + k]);
        for (i = k + 1; i < n; i++) {
            double a = fabs(M[i * n + k]);
            if (a > best) { best = a; p = i; }
        }
        if (best == 0.0 || !isfinite(best)) return -1;
        piv[k] = p;
        if (p != k) {
            for (j = 0; j < n; j++) {
                double t = M[k * n + j];
                M[k * n + j] = M[p * n + j];
                M[p * n + j] = t;
            }
        }
        for (i = k + 1; i < n; i++) {
            double l = M[i * n + k] / M[k * n + k];
            M[i * n + k] = l;
            if (l != 0.0)
                for (j = k + 1; j < n; j++) M[i * n + j] -= l * M[k * n + j];
        }
    }
    return 0;
}

/* Solve with the column-major factors MT (column-oriented substitution: independent updates that
 * vectorize, instead of one dependent dot-product chain per row). */
static void lu_solve(const double *MT, const double *dinv, const int *piv, double *b) {
    int i, j, n = LS_NZ;
    for (i = 0; i < n; i++) {
        if (piv[i] != i) { double t = b[i]; b[i] = b[piv[i]]; b[piv[i]] = t; }
    }
    for (j = 0; j < n - 1; j++) {
        const double bj = b[j], *col = MT + j * n;
        for (i = j + 1; i < n; i++) b[i] -= col[i] * bj;
    }
    for (j = n - 1; j >= 0; j--) {
        const double *col = MT + j * n;
        const double bj = b[j] * dinv[j];
        b[j] = bj;
        for (i = 0; i < j; i++) b[i] -= col[i] * bj;
    }
}

/* Build and factor M = I - h (A kron J) at state x. */
static int prepare_newton_matrix(ls_instance *inst, const double *x, double h) {
    int i, j, a, b, n = LS_NX;
    if (ls_eval_jac_f(x, inst->u, inst->p, inst->J, inst->Bu) != 0) return -1;
    inst->n_jacobians++;
    for (a = 0; a < 2; a++)
        for (b = 0; b < 2; b++)
            for (i = 0; i < n; i++)
                for (j = 0; j < n; j++) {
                    double v = -h * RADAU_A[a][b] * inst->J[i + j * n]; /* J is column-major */
                    if (a == b && i == j) v += 1.0;
                    inst->M[(a * n + i) * LS_NZ + (b * n + j)] = v;
                }
    if (lu_factor(inst->M, inst->piv) != 0) return -1;
    for (i = 0; i < LS_NZ; i++) {
        for (j = 0; j < LS_NZ; j++) inst->MT[j * LS_NZ + i] = inst->M[i * LS_NZ + j];
        inst->dinv[i] = 1.0 / inst->M[i * LS_NZ + i];
    }
    inst->M_h = h;
    inst->M_valid = 1;
    return 0;
}

/* One Radau IIA step of size h from inst->x; on success updates inst->x and returns 0.
 * Attempt 0: the cached Newton matrix (if built for this h) and the extrapolated stage values of the
 * previous step as initial guess; attempt 1: a fresh Jacobian, same guess; attempt 2: a fresh
 * Jacobian and a zero guess. Redundant attempts are skipped. */
static int radau_step(ls_instance *inst, double h) {
    double Z[LS_NZ], R[LS_NZ], F[LS_NZ], xs[LS_NX], winv[LS_NX];
    int it, i, a, attempt, n = LS_NX;
    int have_guess = inst->Z_valid && inst->Z_h == h, was_fresh = 0;
    for (i = 0; i < n; i++) winv[i] = 1.0 / (LS_NEWTON_TOL * (1.0 + fabs(inst->x[i])));
    for (attempt = 0; attempt < 3; attempt++) {
        double prev = 0.0;
        int converged = 0;
        if (attempt == 1 && was_fresh) continue; /* attempt 0 already had a fresh matrix */
        if (attempt == 2 && !have_guess) break;
        if (attempt > 0 || !inst->M_valid || inst->M_h != h) {
            if (!(attempt == 2 && was_fresh) && prepare_newton_matrix(inst, inst->x, h) != 0) return -1;
            was_fresh = 1;
        }
        if (attempt < 2 && have_guess) {
            /* extrapolate the previous step's collocation polynomial (nodes 0, 1/3, 1) to the new stages */
            for (i = 0; i < n; i++) {
                double z1 = inst->Z_prev[i], z2 = inst->Z_prev[n + i];
                Z[i] = -2.0 * z1 + z2;
                Z[n + i] = -9.0 * z1 + 4.0 * z2;
            }
        } else {
            memset(Z, 0, sizeof Z);
        }
        for (it = 0; it < LS_MAX_NEWTON; it++) {
            double nrm = 0.0;
            for (a = 0; a < 2; a++) {
                for (i = 0; i < n; i++) xs[i] = inst->x[i] + Z[a * n + i];
                if (ls_eval_f(xs, inst->u, inst->p, F + a * n) != 0) return -1;
                inst->n_f_evals++;
            }
            for (a = 0; a < 2; a++)
                for (i = 0; i < n; i++)
                    R[a * n + i] = -(Z[a * n + i] - h * (RADAU_A[a][0] * F[i] + RADAU_A[a][1] * F[n + i]));
            lu_solve(inst->MT, inst->dinv, inst->piv, R);
            for (a = 0; a < 2; a++)
                for (i = 0; i < n; i++) {
                    double e = fabs(R[a * n + i]) * winv[i];
                    Z[a * n + i] += R[a * n + i];
                    if (!(e <= nrm)) nrm = e; /* also catches NaN */
                }
            if (!isfinite(nrm)) break;
            if (nrm <= 1.0) { converged = 1; break; }
            if (it > 0) {
                double theta = nrm / prev; /* contraction rate */
                if (theta >= 0.9) break;   /* too slow or diverging */
                if (nrm * theta / (1.0 - theta) <= 1.0) { converged = 1; break; } /* remaining error small */
            }
            prev = nrm;
        }
        if (converged) {
            for (i = 0; i < n; i++) {
                double v = inst->x[i] + Z[n + i];
                if (!isfinite(v)) { converged = 0; break; }
                xs[i] = v;
            }
        }
        if (converged) {
            memcpy(inst->x, xs, sizeof xs);
            memcpy(inst->Z_prev, Z, sizeof Z);
            inst->Z_h = h;
            inst->Z_valid = 1;
            inst->n_substeps++;
            return 0;
        }
    }
    return -1;
}

static int integrate(ls_instance *inst, double h, int depth) {
    double x0[LS_NX];
    memcpy(x0, inst->x, sizeof x0);
    if (radau_step(inst, h) == 0) return 0;
    memcpy(inst->x, x0, sizeof x0);
    inst->Z_valid = 0;
    if (depth >= LS_MAX_HALVINGS) return -1;
    if (integrate(inst, 0.5 * h, depth + 1) != 0) return -1;
    return integrate(inst, 0.5 * h, depth + 1);
}

ls_status ls_do_step(ls_instance *inst, double t, double H) {
    double x0[LS_NX], hs;
    long long n_sub, k;
    if (!isfinite(H) || !(H > 0.0)) {
        ls_log(inst, LS_ERROR, "logStatusError", "DoStep: communication step size %g s must be finite and > 0", H);
        return LS_ERROR;
    }
    if (!isfinite(t)) {
        ls_log(inst, LS_ERROR, "logStatusError", "DoStep: current communication point %g is not finite", t);
        return LS_ERROR;
    }
    if (fabs(t - inst->time) > 1e-9 * (1.0 + fabs(t))) {
        ls_log(inst, LS_ERROR, "logStatusError",
               "DoStep: current communication point %.17g s differs from the FMU time %.17g s", t, inst->time);
        return LS_ERROR;
    }
    if (H / LS_H_MAX_S > 1e9) {
        ls_log(inst, LS_ERROR, "logStatusError", "DoStep: communication step %g s is too large", H);
        return LS_ERROR;
    }
    n_sub = (long long)ceil(H / LS_H_MAX_S * (1.0 - 1e-12));
    if (n_sub < 1) n_sub = 1;
    hs = H / (double)n_sub;
    memcpy(x0, inst->x, sizeof x0);
    for (k = 0; k < n_sub; k++) {
        if (integrate(inst, hs, 0) != 0) {
            memcpy(inst->x, x0, sizeof x0);
            inst->xdot_valid = 0;
            ls_log(inst, LS_ERROR, "logStatusError",
                   "DoStep: the implicit integrator failed (Newton iteration did not converge after %d "
                   "step halvings) in [%.17g, %.17g] s", LS_MAX_HALVINGS, t, t + H);
            return LS_ERROR;
        }
    }
    inst->time = t + H;
    inst->xdot_valid = 0;
    inst->n_steps++;
    return LS_OK;
}

/* ---------------------------------------------------------------------------------------- */
/* directional derivatives                                                                   */
/* ---------------------------------------------------------------------------------------- */

/* Row of the Jacobian of unknown vr w.r.t. [x; u]; returns 0 on success. */
static int jacobian_row(ls_instance *inst, unsigned vr, const double *A, const double *B, const double *C,
                        const double *D, double *row) {
    int j;
    if (vr >= LS_VR_DX0 && vr < LS_VR_DX0 + LS_NX) {
        int i = (int)(vr - LS_VR_DX0);
        for (j = 0; j < LS_NX; j++) row[j] = A[i + j * LS_NX];
        for (j = 0; j < LS_NU; j++) row[LS_NX + j] = B[i + j * LS_NX];
        return 0;
    }
    if (vr >= LS_VR_Y0 && vr < LS_VR_END) {
        int k = ls_computed_output[vr - LS_VR_Y0];
        for (j = 0; j < LS_NX; j++) row[j] = C[k + j * LS_NY];
        for (j = 0; j < LS_NU; j++) row[LS_NX + j] = D[k + j * LS_NY];
        return 0;
    }
    if (vr >= LS_VR_X0 && vr < LS_VR_X0 + LS_NX) {
        int k;
        for (k = 0; k < LS_NY; k++) {
            if (ls_output_state[k] == (int)(vr - LS_VR_X0)) {
                for (j = 0; j < LS_NX; j++) row[j] = C[k + j * LS_NY];
                for (j = 0; j < LS_NU; j++) row[LS_NX + j] = D[k + j * LS_NY];
                return 0;
            }
        }
    }
    (void)inst;
    return -1;
}

static int known_column(unsigned vr) {
    if (vr >= LS_VR_X0 && vr < LS_VR_X0 + LS_NX) return (int)(vr - LS_VR_X0);
    if (vr >= LS_VR_U0 && vr < LS_VR_U0 + LS_NU) return LS_NX + (int)(vr - LS_VR_U0);
    return -1;
}

ls_status ls_directional_derivative(ls_instance *inst, const unsigned *unknowns, size_t n_unknowns,
                                    const unsigned *knowns, size_t n_knowns, const double *seed,
                                    double *sensitivity, int adjoint) {
    double A[LS_NX * LS_NX], B[LS_NX * LS_NU > 0 ? LS_NX * LS_NU : 1];
    double C[LS_NY * LS_NX], D[LS_NY * LS_NU > 0 ? LS_NY * LS_NU : 1];
    double row[LS_NX + LS_NU];
    size_t a, b;
    const char *fn = adjoint ? "GetAdjointDerivative" : "GetDirectionalDerivative";
    if ((n_unknowns && !unknowns) || (n_knowns && !knowns) || !seed || !sensitivity) {
        ls_log(inst, LS_ERROR, "logStatusError", "%s: null argument", fn);
        return LS_ERROR;
    }
    for (b = 0; b < n_knowns; b++) {
        if (known_column(knowns[b]) < 0) {
            ls_log(inst, LS_ERROR, "logStatusError",
                   "%s: value reference %u ('%s') is not a known (a state or an input)", fn, knowns[b],
                   knowns[b] < LS_VR_END ? ls_vr_name(knowns[b]) : "unknown value reference");
            return LS_ERROR;
        }
    }
    if (ls_eval_jac_f(inst->x, inst->u, inst->p, A, B) != 0 || ls_eval_jac_h(inst->x, inst->u, inst->p, C, D) != 0) {
        ls_log(inst, LS_ERROR, "logStatusError", "%s: Jacobian evaluation failed", fn);
        return LS_ERROR;
    }
    if (adjoint)
        for (b = 0; b < n_knowns; b++) sensitivity[b] = 0.0;
    for (a = 0; a < n_unknowns; a++) {
        double s = 0.0;
        if (jacobian_row(inst, unknowns[a], A, B, C, D, row) != 0) {
            ls_log(inst, LS_ERROR, "logStatusError",
                   "%s: value reference %u ('%s') is not an unknown (a state derivative or an output)", fn,
                   unknowns[a], unknowns[a] < LS_VR_END ? ls_vr_name(unknowns[a]) : "unknown value reference");
            return LS_ERROR;
        }
        for (b = 0; b < n_knowns; b++) {
            double jab = row[known_column(knowns[b])];
            if (adjoint) sensitivity[b] += jab * seed[a];
            else s += jab * seed[b];
        }
        if (!adjoint) sensitivity[a] = s;
    }
    return LS_OK;
}

/* ---------------------------------------------------------------------------------------- */
/* FMU state                                                                                 */
/* ---------------------------------------------------------------------------------------- */

static void fill_snapshot(const ls_instance *inst, ls_snapshot *s) {
    memset(s, 0, sizeof *s);
    s->magic = LS_STATE_MAGIC;
    s->version = LS_STATE_VERSION;
    s->nx = LS_NX;
    s->nu = LS_NU;
    s->np = LS_NP;
    s->mode = inst->mode;
    s->stop_time_defined = inst->stop_time_defined;
    s->time = inst->time;
    s->start_time = inst->start_time;
    s->stop_time = inst->stop_time;
    memcpy(s->x, inst->x, sizeof s->x);
    memcpy(s->u, inst->u, sizeof s->u);
    memcpy(s->p, inst->p, sizeof s->p);
    s->n_steps = inst->n_steps;
}

static int snapshot_ok(ls_instance *inst, const ls_snapshot *s, const char *fn) {
    if (!s || s->magic != LS_STATE_MAGIC || s->version != LS_STATE_VERSION || s->nx != LS_NX ||
        s->nu != LS_NU || s->np != LS_NP) {
        ls_log(inst, LS_ERROR, "logStatusError", "%s: not an FMU state of %s (bad header)", fn, LS_MODEL_IDENTIFIER);
        return 0;
    }
    return 1;
}

ls_status ls_state_get(ls_instance *inst, void **state) {
    ls_snapshot *s;
    if (!state) {
        ls_log(inst, LS_ERROR, "logStatusError", "GetFMUState: null state pointer");
        return LS_ERROR;
    }
    s = (ls_snapshot *)(*state ? *state : inst->alloc(1, sizeof(ls_snapshot)));
    if (!s) {
        ls_log(inst, LS_ERROR, "logStatusError", "GetFMUState: out of memory");
        return LS_ERROR;
    }
    if (*state && !snapshot_ok(inst, s, "GetFMUState")) return LS_ERROR;
    fill_snapshot(inst, s);
    *state = s;
    return LS_OK;
}

ls_status ls_state_set(ls_instance *inst, const void *state) {
    const ls_snapshot *s = (const ls_snapshot *)state;
    if (!snapshot_ok(inst, s, "SetFMUState")) return LS_ERROR;
    inst->mode = s->mode;
    inst->stop_time_defined = s->stop_time_defined;
    inst->time = s->time;
    inst->start_time = s->start_time;
    inst->stop_time = s->stop_time;
    memcpy(inst->x, s->x, sizeof inst->x);
    memcpy(inst->u, s->u, sizeof inst->u);
    memcpy(inst->p, s->p, sizeof inst->p);
    inst->n_steps = s->n_steps;
    inst->xdot_valid = 0;
    inst->M_valid = 0;
    inst->Z_valid = 0;
    return LS_OK;
}

ls_status ls_state_free(ls_instance *inst, void **state) {
    if (!state || !*state) return LS_OK;
    if (!snapshot_ok(inst, (const ls_snapshot *)*state, "FreeFMUState")) return LS_ERROR;
    ((ls_snapshot *)*state)->magic = 0;
    inst->release(*state);
    *state = NULL;
    return LS_OK;
}

size_t ls_state_size(void) { return sizeof(ls_snapshot); }

ls_status ls_state_serialize(ls_instance *inst, const void *state, char *bytes, size_t size) {
    if (!snapshot_ok(inst, (const ls_snapshot *)state, "SerializeFMUState")) return LS_ERROR;
    if (!bytes || size != sizeof(ls_snapshot)) {
        ls_log(inst, LS_ERROR, "logStatusError", "SerializeFMUState: buffer of %zu bytes, expected %zu", size,
               sizeof(ls_snapshot));
        return LS_ERROR;
    }
    memcpy(bytes, state, sizeof(ls_snapshot));
    return LS_OK;
}

ls_status ls_state_deserialize(ls_instance *inst, const char *bytes, size_t size, void **state) {
    ls_snapshot tmp, *s;
    if (!bytes || !state || size != sizeof(ls_snapshot)) {
        ls_log(inst, LS_ERROR, "logStatusError", "DeserializeFMUState: %zu bytes, expected %zu", size,
               sizeof(ls_snapshot));
        return LS_ERROR;
    }
    memcpy(&tmp, bytes, sizeof tmp);
    if (!snapshot_ok(inst, &tmp, "DeserializeFMUState")) return LS_ERROR;
    s = (ls_snapshot *)(*state ? *state : inst->alloc(1, sizeof(ls_snapshot)));
    if (!s) {
        ls_log(inst, LS_ERROR, "logStatusError", "DeserializeFMUState: out of memory");
        return LS_ERROR;
    }
    memcpy(s, &tmp, sizeof tmp);
    *state = s;
    return LS_OK;
}
