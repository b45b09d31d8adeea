/* The plan of the DRC law, internal to drc_law.c (drc_plan.c). */
#ifndef DRC_PLAN_H
#define DRC_PLAN_H

#include "drc_law.h"

/* beta of every joint at l (the RK4 stages' path); q and beta at l (the outputs' path).
 * Return 0, or 1 with a message (planner mode: l before the oldest sample kept). */
int drc_plan_beta(const DrcLaw *law, double l, double *beta, char *msg, size_t len);
int drc_plan_at(const DrcLaw *law, double l, double *q, double *beta, char *msg, size_t len);
/* d2q_plan/dl2 of every joint at l (the strain maps' input). */
int drc_plan_accel(const DrcLaw *law, double l, double *acc, char *msg, size_t len);

#if DRC_PLAN_INPUT
/* What an append changed (PlanHistory.append's token), to undo a step that failed. */
typedef struct {
    int first, count, dropped;
    double q[DRC_R], qd[DRC_R];
} DrcHistoryUndo;

void drc_history_reset(DrcLaw *law, double t0);          /* the rest sample (t0, q_start, 0) */
double drc_history_latest(const DrcLaw *law);           /* time of the latest sample [s] */
void drc_history_append(DrcLaw *law, double t, const double *q, const double *qd, DrcHistoryUndo *undo);
void drc_history_undo(DrcLaw *law, const DrcHistoryUndo *undo);
#endif

#endif
