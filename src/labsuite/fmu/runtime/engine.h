/*
 * engine.h - labsuite's FMI-version-independent model engine: instance data, lifecycle modes,
 * get/set by value reference with checks, the implicit co-simulation integrator, directional
 * derivatives and FMU-state snapshots. fmi2Functions.c and fmi3Functions.c are thin adapters.
 */
#ifndef LS_ENGINE_H
#define LS_ENGINE_H

#include <stddef.h>
#include "model.h"

/* Same numeric values as fmi2Status and fmi3Status (OK .. Fatal). */
typedef enum { LS_OK = 0, LS_WARNING = 1, LS_DISCARD = 2, LS_ERROR = 3, LS_FATAL = 4 } ls_status;

typedef enum { LS_MODEL_EXCHANGE = 0, LS_CO_SIMULATION = 1 } ls_kind;

/* Lifecycle modes as bits, so that each call can state the set of modes it is allowed in. */
enum {
    LS_INSTANTIATED = 1 << 0,
    LS_INIT = 1 << 1,
    LS_EVENT = 1 << 2,
    LS_CONT = 1 << 3,
    LS_STEP = 1 << 4,       /* FMI 2 stepComplete, FMI 3 Step Mode */
    LS_TERMINATED = 1 << 5,
    LS_ERROR_MODE = 1 << 6,
    LS_FATAL_MODE = 1 << 7
};
#define LS_ANY_MODE 0xFF

#define LS_MAGIC 0x4C534D31u /* "LSM1" */
#define LS_STATE_MAGIC 0x4C535331u /* "LSS1" */
#define LS_STATE_VERSION 1u

typedef struct ls_instance ls_instance;
typedef void (*ls_log_fn)(ls_instance *inst, ls_status status, const char *category, const char *message);
typedef void *(*ls_alloc_fn)(size_t n, size_t size);
typedef void (*ls_free_fn)(void *p);

#define LS_NZ (2 * LS_NX)

struct ls_instance {
    unsigned magic;
    int fmi_version;
    ls_kind kind;
    int mode;
    int logging_on;
    char *name;
    ls_log_fn log;
    void *env;
    const void *callbacks;
    ls_alloc_fn alloc;
    ls_free_fn release;
    double time;
    double start_time;
    double stop_time;
    int stop_time_defined;
    double x[LS_NX];
    double u[LS_NU];
    double p[LS_NP];
    double xdot[LS_NX];
    int xdot_valid;
    /* integrator workspace (not part of the FMU state) */
    double J[LS_NX * LS_NX];
    double Bu[LS_NX * LS_NU];
    double M[LS_NZ * LS_NZ];  /* LU factors, row-major (factorization workspace) */
    double MT[LS_NZ * LS_NZ]; /* the same factors column-major, for contiguous solves */
    double dinv[LS_NZ];       /* 1 / diagonal of U */
    int piv[LS_NZ];
    double M_h;
    int M_valid;
    double Z_prev[LS_NZ]; /* stage increments of the last step (initial guess of the next one) */
    double Z_h;
    int Z_valid;
    unsigned long long n_steps;
    unsigned long long n_substeps;
    unsigned long long n_jacobians;
    unsigned long long n_f_evals;
};

/* Snapshot for get/set/serialize FMU state (plain old data, serialized bytewise with a header). */
typedef struct {
    unsigned magic;
    unsigned version;
    unsigned nx, nu, np;
    int mode;
    int stop_time_defined;
    double time, start_time, stop_time;
    double x[LS_NX];
    double u[LS_NU];
    double p[LS_NP];
    unsigned long long n_steps;
} ls_snapshot;

ls_instance *ls_instantiate(int fmi_version, ls_kind kind, const char *name, const char *token,
                            ls_log_fn log, void *env, const void *callbacks, ls_alloc_fn alloc,
                            ls_free_fn release, int logging_on, ls_status *status);
void ls_free(ls_instance *inst);
int ls_valid(const ls_instance *inst);
void ls_log(ls_instance *inst, ls_status status, const char *category, const char *fmt, ...)
#ifdef __GNUC__
    __attribute__((format(printf, 4, 5)))
#endif
    ;
/* Returns 1 if the instance is valid and in one of the allowed modes, else logs and returns 0. */
int ls_allowed(ls_instance *inst, const char *function, int modes);
void ls_reset(ls_instance *inst);

ls_status ls_get_real(ls_instance *inst, const unsigned *vr, size_t n, double *value);
ls_status ls_set_real(ls_instance *inst, const unsigned *vr, size_t n, const double *value);
ls_status ls_compute_derivatives(ls_instance *inst);
ls_status ls_set_states(ls_instance *inst, const double *x, size_t n);
ls_status ls_set_time(ls_instance *inst, double t);
/* Integrate over [t, t + h] with inputs held (ZOH). */
ls_status ls_do_step(ls_instance *inst, double current_time, double h);
ls_status ls_directional_derivative(ls_instance *inst, const unsigned *unknowns, size_t n_unknowns,
                                    const unsigned *knowns, size_t n_knowns, const double *seed,
                                    double *sensitivity, int adjoint);
ls_status ls_state_get(ls_instance *inst, void **state);
ls_status ls_state_set(ls_instance *inst, const void *state);
ls_status ls_state_free(ls_instance *inst, void **state);
size_t ls_state_size(void);
ls_status ls_state_serialize(ls_instance *inst, const void *state, char *bytes, size_t size);
ls_status ls_state_deserialize(ls_instance *inst, const char *bytes, size_t size, void **state);
const char *ls_vr_name(unsigned vr);

#endif
