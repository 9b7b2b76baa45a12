/*
 * model.h - the narrow contract between one generated model and labsuite's FMI runtime.
 *
 * A model is three generated files:
 *   config.h      sizes, value-reference layout, identifiers, integrator settings (#defines),
 *   model_data.c  names, units, start values and flags of every variable (the tables below),
 *   model_eqs.c   CasADi-generated C for f, h and their Jacobians, wrapped by ls_eval_*.
 * The runtime (engine.c, fmi2Functions.c, fmi3Functions.c) is the same for every model.
 *
 * Value references: 0 = time, then the LS_NX states, the LS_NX state derivatives, the LS_NU
 * inputs, the LS_NP parameters and the LS_NYC computed outputs, in model order (LS_VR_* below).
 * An output is either a state (ls_output_state[k] >= 0: it has the state's value reference) or a
 * computed output y_k = h_k(x, u, p) (ls_output_state[k] == -1) with its own value reference
 * LS_VR_Y0 + j, where ls_computed_output[j] == k. Plants have LS_NYC == 0 (outputs are states).
 * Dense matrices are column-major (CasADi's layout): A[i + j * rows].
 */
#ifndef LS_MODEL_H
#define LS_MODEL_H

#include "config.h"

#ifndef LS_NYC
#define LS_NYC 0
#endif

#define LS_VR_TIME 0u
#define LS_VR_X0 1u
#define LS_VR_DX0 (LS_VR_X0 + LS_NX)
#define LS_VR_U0 (LS_VR_DX0 + LS_NX)
#define LS_VR_P0 (LS_VR_U0 + LS_NU)
#define LS_VR_Y0 (LS_VR_P0 + LS_NP)
#define LS_VR_END (LS_VR_Y0 + LS_NYC)

extern const char *const ls_state_names[LS_NX];
extern const char *const ls_input_names[LS_NU];
extern const char *const ls_param_names[LS_NP];
extern const double ls_x_start[LS_NX];
extern const double ls_u_start[LS_NU];
extern const double ls_p_start[LS_NP];
extern const int ls_p_tunable[LS_NP];   /* 1: tunable (settable after initialization), 0: fixed */
extern const int ls_p_positive[LS_NP];  /* 1: must be > 0 */
extern const char *const ls_output_names[LS_NY];
extern const int ls_output_state[LS_NY]; /* output k is state ls_output_state[k], or -1: computed output */
extern const int ls_computed_output[LS_NYC > 0 ? LS_NYC : 1]; /* computed output j is output k */

/* xdot = f(x, u, p); returns 0 on success. */
int ls_eval_f(const double *x, const double *u, const double *p, double *xdot);
/* A = df/dx (LS_NX x LS_NX), B = df/du (LS_NX x LS_NU), dense column-major. */
int ls_eval_jac_f(const double *x, const double *u, const double *p, double *A, double *B);
/* y = h(x, u, p). */
int ls_eval_h(const double *x, const double *u, const double *p, double *y);
/* C = dh/dx (LS_NY x LS_NX), D = dh/du (LS_NY x LS_NU), dense column-major. */
int ls_eval_jac_h(const double *x, const double *u, const double *p, double *C, double *D);

#endif
