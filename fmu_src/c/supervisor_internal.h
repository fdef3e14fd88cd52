/* The UnfalsifiedSupervisor's own files and what they share (not part of the FMI layer).
 *
 * The model is cut like its numpy core (auvcosim/model/):
 *     supervisor.c  switching, the pending update, outputs, configuration, FMU state
 *                   (supervisor.py)
 *     costs.c       integrals, Gram forms and the costs of candidates (costs.py)
 *     refine.c      one refinement of one unit of the bank (refine.py)
 *     boxmin.c      the minimiser of a cost ratio over a box of (M, D) (boxmin.py)
 *     bank.c        the bank_file reader (supervisor.load_bank)
 * Everything here has internal linkage in the FMU's binary (-fvisibility=hidden).
 */
#ifndef AUVCOSIM_SUPERVISOR_INTERNAL_H
#define AUVCOSIM_SUPERVISOR_INTERNAL_H

#include <stddef.h>

#include "variables.h"
#include "fmu.h"

/* MAX_CANDIDATES: variables.h (from auvcosim/model/rules.py) */
#define MAX_BANK_BYTES (256L * 1024L * 1024L)
#define N_PAR 8

/* PARAMETER_ORDER, and the columns of M and D per DOF (supervisor.c) */
extern const char *const PARAMETER_ORDER[N_PAR];
extern const int M_COL[4];
extern const int D_COL[4];

/* for the ordering of a refinement: costs descending, ties by the higher index first */
typedef struct Ranked {
    double cost;
    size_t index;
} Ranked;

/* The state an FMU state saves, besides the arrays (flat). */
typedef struct {
    int configured;
    int n; /* bank size */
    /* configuration (a state loaded into another instance carries its own) */
    double lambda1, lambda2, alpha, rho, hysteresis, forgetting;
    int measured_force, selection, cost_form;
    /* committed state */
    double Zs[2][12]; /* [F; F_dot] of the channels T, |v| v, eta_dd (4 each) */
    double IT;        /* int |T|^2 */
    double T_prev[4];
    double vc_prev[3]; /* the known current read at the last point */
    int selected, n_switches, started;
    double h_last, t_start;
    /* beyond the paper: the candidate in the loop per DOF (bank row, Mh, Dh), int T_d^2,
     * the Gram matrices G_d and g_d g_d^T (row major 4 x 4 per DOF), the points so far */
    int loop_rows[4];
    double loop_M[4], loop_D[4];
    double IT_dof[4];
    double G[4][16], gg[4][16];
    int n_points;
    /* refinement */
    int seed, n_refinements, continuous;
    double refine_period, refine_fraction, lo[N_PAR], hi[N_PAR];
} Fixed;

/* What the next step commits (the arrays are Sup's I_new, q_new, J, J_dof). */
typedef struct {
    double Zs[2][12];
    double IT;
    int best, selected;
    double T[4];
    /* beyond the paper */
    double IT_dof[4];
    double G[4][16], gg[4][16];
    int rows[4];
    double M[4], D[4];
    double J_loop, e_loop;
    int changed, refined;
} Pending;

typedef struct {
    Fixed f;
    /* arrays of n: bank n x 8; Mh, Dh, a, b n x 4 (candidate major); the integrals I and the
     * integrands q ([|e|^2; |r|^2]: 2 x n joint, 2 x 4 x n per DOF, none with cost_form 1) */
    double *bank, *Mh, *Dh, *a, *b, *I, *q;
    /* the pending update's arrays: I_new, q_new (as I, q; with cost_form 1 I_new holds the
     * forms' Ie, Ir per DOF, 2 x 4 x n), J (n), J_dof (4 x n, selection 1) */
    double *I_new, *q_new, *J, *J_dof;
    /* refinement: the bank a refinement pending makes (bank, Mh, Dh, a, b) and scratch */
    double *alt_bank, *alt_Mh, *alt_Dh, *alt_a, *alt_b, *column;
    struct Ranked *order;
    /* the update last computed by model_outputs (valid: for the current inputs and state;
     * the layer refreshes the outputs before a step whenever an input changed) */
    Pending pend;
    int pend_valid;
    /* caches of the step's filter (a pure function of h) */
    int have_filter;
    double filter_h, Ad[2][2], Bd[2];
} Sup;

/* ---- supervisor.c ------------------------------------------------------------------------ */

/* Allocate the arrays of a bank of n (the bank itself included) for the modes of m->f.
 * 0: out of memory (logged). */
int alloc_arrays(Instance *c, Sup *m, size_t n);

/* ---- bank.c ------------------------------------------------------------------------------ */

/* load_bank(path): the bank into m (m->f.n and the arrays).  0 on error (logged, naming
 * bank_file and, for a bad row, its line among the non-blank rows, as load_bank counts). */
int load_bank(Instance *c, Sup *m, const char *path);

/* ---- costs.c ----------------------------------------------------------------------------- */

double fading_integral(double I, double f_prev, double f, double half_h, double delta);
size_t argmin(const double *x, size_t n);
void candidate_forms(const double *G, double a, double b, double out[3]);
void joint_costs(const Fixed *f, const double *Ie, const double *Ir, double IT, double *J);
void quadratic_forms(const Sup *m, const double G4[4][16], double *Ie, double *Ir);
void ratio_matrices(const double *G, double IT, double alpha, double rho, double A[3][3],
                    double B[3][3]);

/* ---- refine.c ---------------------------------------------------------------------------- */

void refine_unit(Sup *m, double *bank, const double *J, int keep, const int *cols, int k,
                 const double *lo, const double *hi, unsigned unit, int pairwise, Ranked *order,
                 double *column);

/* ---- boxmin.c ---------------------------------------------------------------------------- */

void box_minimum(const double A[3][3], const double B[3][3], double m_lo, double m_hi, double d_lo,
                 double d_hi, double *M, double *D);

#endif
