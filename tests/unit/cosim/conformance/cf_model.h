/*
 * cf_model.h - the contract between one conformance model and the shared FMI glue (cf_fmi.c).
 *
 * A model file defines CF_NX (continuous states), CF_NZ (event indicators), CF_H (fixed internal
 * step of the co-simulation solver, s), the struct cf_data (its variables), and the static
 * functions declared at the end of this header. cf_fmi.c includes the model file named by the
 * macro CF_MODEL and implements FMI 2.0 (CF_FMI == 2) or FMI 3.0 (CF_FMI == 3) ModelExchange and
 * CoSimulation on top of it (CS: explicit Euler on CF_H sub-steps with time, state and step
 * events handled at the sub-step ends).
 */
#ifndef CF_MODEL_H
#define CF_MODEL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef enum {
    T_F64, T_F32, T_I8, T_U8, T_I16, T_U16, T_I32, T_U32, T_I64, T_U64, T_BOOL, T_STR, T_BIN
} cf_type;

typedef struct cf_inst cf_inst;

/* event-update outputs the model sets in m_event */
typedef struct {
    bool new_discrete_needed;
    bool terminate;
    bool states_changed;
    bool next_event_defined;
    double next_event_time;
} cf_event_info;

#endif
