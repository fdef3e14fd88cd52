/* ReferenceTrajectory: the circle of the paper's eq. 37 at constant depth and heading,
 *
 *     x_des = xc + R sin(w t),  y_des = yc + R cos(w t),  z_des = depth,  psi_des = heading,
 *
 * with its first and second time derivatives; the same operations as
 * auvcosim/model/trajectory.py (Trajectory._evaluate).  No inputs and no states: the outputs
 * are a function of the time (CS: the current communication point; ME: fmi2SetTime).
 */
#include <math.h>
#include <string.h>

#include "variables.h"
#include "fmu.h"

typedef struct {
    double radius, omega, x_center, y_center, depth, heading;
} Trajectory;

void *model_new(Instance *c) { return fmu_calloc(c, 1, sizeof(Trajectory)); }

void model_free(Instance *c)
{
    fmu_free(c, c->model);
    c->model = NULL;
}

fmi2Status model_exit_initialization(Instance *c)
{
    Trajectory *s = c->model;
    /* the rules of auvcosim/model/rules.py, generated (checks.c) */
    if (!model_check_parameters(c, c->real, c->integer, c->string))
        return fmi2Error;
    s->radius = c->real[VR_radius];
    s->omega = c->real[VR_omega];
    s->x_center = c->real[VR_x_center];
    s->y_center = c->real[VR_y_center];
    s->depth = c->real[VR_depth];
    s->heading = c->real[VR_heading];
    model_outputs(c);
    return fmi2OK;
}

void model_outputs(Instance *c)
{
    const Trajectory *s = c->model;
    double w = s->omega, r = s->radius;
    double sn = sin(w * c->time), cs = cos(w * c->time);
    double *y = c->real;
    y[VR_x_des] = s->x_center + r * sn;
    y[VR_y_des] = s->y_center + r * cs;
    y[VR_z_des] = s->depth;
    y[VR_psi_des] = s->heading;
    y[VR_x_des_dot] = r * w * cs;
    y[VR_y_des_dot] = -r * w * sn;
    y[VR_z_des_dot] = 0.0;
    y[VR_psi_des_dot] = 0.0;
    y[VR_x_des_ddot] = -r * w * w * sn;
    y[VR_y_des_ddot] = -r * w * w * cs;
    y[VR_z_des_ddot] = 0.0;
    y[VR_psi_des_ddot] = 0.0;
}

fmi2Status model_do_step(Instance *c, double h)
{
    double t = c->time;
    c->time = t + h; /* the outputs at the end of the step (the time the layer sets next) */
    model_outputs(c);
    c->time = t;
    return fmi2OK;
}

size_t model_state_size(const Instance *c)
{
    (void)c;
    return sizeof(Trajectory);
}

void model_state_save(const Instance *c, unsigned char *buf)
{
    memcpy(buf, c->model, sizeof(Trajectory));
}

fmi2Status model_state_load(Instance *c, const unsigned char *buf, size_t size, int stepping)
{
    (void)stepping; /* six doubles: any values are harmless (no index, no count) */
    if (size != sizeof(Trajectory)) {
        fmu_log(c, fmi2Error, "ReferenceTrajectory: FMU state of %zu bytes, expected %zu", size,
                sizeof(Trajectory));
        return fmi2Error;
    }
    memcpy(c->model, buf, sizeof(Trajectory));
    return fmi2OK;
}

/* Model Exchange: no continuous states, no events */
void model_get_states(const Instance *c, double *x)
{
    (void)c;
    (void)x;
}
void model_set_states(Instance *c, const double *x)
{
    (void)c;
    (void)x;
}
void model_derivatives(Instance *c, double *dx)
{
    (void)c;
    (void)dx;
}
double model_next_event_time(const Instance *c)
{
    (void)c;
    return -1.0;
}
void model_event_update(Instance *c) { (void)c; }
