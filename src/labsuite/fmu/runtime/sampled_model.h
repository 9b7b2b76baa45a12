/*
 * sampled_model.h - the contract between a labsuite sampled/source model and its FMI glue (sampled_fmi.c).
 *
 * The FMU has only Real (FMI 3: Float64) scalar variables; the value reference of a variable is its index in
 * ls_inst.v (0 is the independent variable time). The generated header sampled_data.h defines LS_NV, the
 * causality of every variable (ls_causality: LS_INDEPENDENT, LS_INPUT, LS_OUTPUT, LS_TUNABLE, LS_FIXED), the
 * start values (ls_start) and the model's constants. The model file (sampled_delayed_pi.c or
 * sampled_source.c) implements:
 *
 *   m_init(c, msg, n)   at ExitInitializationMode: check the parameters, allocate the model state;
 *                       nonzero (with a message) refuses them
 *   m_outputs(c)        the outputs at c->time from the current inputs and the model state (a sample due at
 *                       c->time uses the current inputs: direct feedthrough at the sampling instants)
 *   m_advance(c, t, h)  commit the samples in [t, t + h) (the inputs are held over the step)
 *   m_free(c)           release the model state
 *
 * Co-Simulation only (no continuous states: see docs/controller_fmu.md for why there is no Model Exchange).
 */
#ifndef LS_SAMPLED_MODEL_H
#define LS_SAMPLED_MODEL_H

#include <stddef.h>

enum { LS_INDEPENDENT = 0, LS_INPUT = 1, LS_OUTPUT = 2, LS_TUNABLE = 3, LS_FIXED = 4 };

#include "sampled_data.h"

typedef struct ls_inst {
    int mode;
    double time;
    double t0;
    double v[LS_NV];
    char name[128];
    void *env;
    void *logger;
    int logging;
    void *m; /* the model's state (m_init allocates it) */
} ls_inst;

static int m_init(ls_inst *c, char *msg, size_t n);
static void m_outputs(ls_inst *c);
static void m_advance(ls_inst *c, double t, double h);
static void m_free(ls_inst *c);

#endif
