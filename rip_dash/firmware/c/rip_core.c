/* rip_core.c: see rip_core.h. */
#include <math.h>
#include <string.h>
#include "rip_core.h"
#include "rip_link.h"

#ifdef RIP_F64
#define RIP_FLOOR floor
#define RIP_FABS fabs
#define RIP_COS cos
#else
#define RIP_FLOOR floorf
#define RIP_FABS fabsf
#define RIP_COS cosf
#endif
#define RIP_PI ((rip_real)3.141592653589793)
#define RIP_TURN ((rip_real)6.283185307179586) /* one turn [rad] */

/* The set's layout: f32 arrays in this order after the head (rows x columns; 0 is nc). */
static const uint8_t rip_set_shape[9][2] = {
    {0, 0}, {0, 2}, {0, 1}, {1, 2}, {0, 1}, {4, 0}, {4, 2}, {0, 2}, {0, 1}};

static int rip_finite(float v)
{
    return v - v == 0.0f; /* false for NaN and the infinities */
}

int rip_core_check(const uint8_t *set, uint32_t n, uint32_t max_nc)
{
    uint32_t nc, flags, i, floats;
    float enter, exitw;
    if (n < RIP_SET_HEAD) return RIP_SET_BAD;
    nc = set[24];
    flags = set[25];
    if (nc < 1u || (flags & ~3u) != 0u) return RIP_SET_BAD;
    if (nc > max_nc || nc > RIP_MAX_NC) return RIP_SET_TOO_BIG;
    if (n != RIP_SET_LENGTH(nc, flags)) return RIP_SET_BAD;
    floats = nc * nc + 11u * nc + 10u;
    for (i = 0; i < 3u; i++)
        if (!rip_finite(rip_get_f32(set + 12u + 4u * i))) return RIP_SET_BAD;
    enter = rip_get_f32(set + 16);
    exitw = rip_get_f32(set + 20);
    if (!(rip_get_f32(set + 12) > 0.0f && enter > 0.0f && enter <= exitw)) return RIP_SET_BAD;
    if (rip_get_u32(set) == 0u || rip_get_u32(set + 4) < 2u || rip_get_u32(set + 8) < 2u)
        return RIP_SET_BAD;
    for (i = 0; i < floats; i++)
        if (!rip_finite(rip_get_f32(set + RIP_SET_HEAD + 4u * i))) return RIP_SET_BAD;
    for (i = 0; i < nc; i++)
        if (set[RIP_SET_HEAD + 4u * floats + i] > 1u) return RIP_SET_BAD;
    if (flags & RIP_SET_COPY)
        for (i = 0; i < nc; i++) {
            int8_t j = (int8_t)set[RIP_SET_HEAD + 4u * floats + nc + i];
            if (j < -1 || j >= (int32_t)nc) return RIP_SET_BAD;
        }
    if (flags & RIP_SET_SWING) {
        const uint8_t *sw = set + n - 44u;
        for (i = 0; i < 11u; i++)
            if (!rip_finite(rip_get_f32(sw + 4u * i))) return RIP_SET_BAD;
        if (!(rip_get_f32(sw + 36) > 0.0f)) return RIP_SET_BAD; /* a_m: the motor's authority */
    }
    return RIP_SET_OK;
}

/* Where element (r, c) of the set's array k goes, and the mask it marks when not zero. */
static rip_real *rip_set_target(rip_params_t *p, uint32_t k, uint32_t r, uint32_t c, uint8_t **mask,
                                uint8_t *bit)
{
    *bit = (uint8_t)(1u << c);
    switch (k) {
    case 0: *mask = &p->A_nz[r]; return &p->A[r][c];
    case 1: *mask = &p->B_nz[r]; return &p->B[r][c];
    case 2: *mask = &p->C_nz; *bit = (uint8_t)(1u << r); return &p->C[r];
    case 3: *mask = &p->D_nz; return &p->D[c];
    case 4: *mask = 0; return &p->E[r];
    case 5: *mask = &p->Ce_nz[r]; return &p->Ce[r][c];
    case 6: *mask = &p->De_nz[r]; return &p->De[r][c];
    case 7: *mask = 0; return &p->G[r][c];
    default: *mask = 0; return &p->W[r];
    }
}

/* acc + sum of row[j] x[j] over the nonzero coefficients (mask), j ascending: the reference's
 * order; a zero coefficient's product changes no finite sum but the sign of a zero. */
static rip_real rip_dot(rip_real acc, const rip_real *row, uint8_t mask, const rip_real *x)
{
    uint8_t j;
    for (j = 0; mask; j++, mask = (uint8_t)(mask >> 1))
        if (mask & 1u) acc += row[j] * x[j];
    return acc;
}


/* The masks come from the floats' bits (not zero: any bit but the sign's), integer work only:
 * a set is loaded at a sample boundary, inside a board's sample period. */
void rip_core_load(rip_params_t *p, const uint8_t *set, float theta_limit)
{
    uint32_t nc = set[24], k, r, c, rows, cols, pos = RIP_SET_HEAD;
    uint8_t *mask, bit;
    p->ts_us = rip_get_u32(set);
    p->counts_theta = rip_get_u32(set + 4);
    p->counts_alpha = rip_get_u32(set + 8);
    /* the step in double, then rounded: the generated float build's RIP_*_RAD_PER_COUNT */
    p->theta_step = (rip_real)(6.283185307179586 / (double)p->counts_theta);
    p->alpha_step = (rip_real)(6.283185307179586 / (double)p->counts_alpha);
    p->vmax = (rip_real)rip_get_f32(set + 12);
    p->catch_enter = (rip_real)rip_get_f32(set + 16);
    p->catch_exit = (rip_real)rip_get_f32(set + 20);
    p->theta_limit = (rip_real)theta_limit;
    p->nc = (uint8_t)nc;
    p->swing = (uint8_t)((set[25] & RIP_SET_SWING) != 0u);
    p->copy = (uint8_t)((set[25] & RIP_SET_COPY) != 0u);
    memset(p->A_nz, 0, sizeof p->A_nz);
    memset(p->B_nz, 0, sizeof p->B_nz);
    memset(p->Ce_nz, 0, sizeof p->Ce_nz);
    memset(p->De_nz, 0, sizeof p->De_nz);
    p->C_nz = p->D_nz = 0;
    for (k = 0; k < 9u; k++) {
        rows = rip_set_shape[k][0] ? rip_set_shape[k][0] : nc;
        cols = rip_set_shape[k][1] ? rip_set_shape[k][1] : nc;
        for (r = 0; r < rows; r++)
            for (c = 0; c < cols; c++, pos += 4u) {
                *rip_set_target(p, k, r, c, &mask, &bit) = (rip_real)rip_get_f32(set + pos);
                if (mask && (rip_get_u32(set + pos) & 0x7FFFFFFFul)) *mask = (uint8_t)(*mask | bit);
            }
    }
    for (r = 0; r < nc; r++) p->reset[r] = set[pos + r];
    pos += nc;
    for (r = 0; r < nc; r++) p->catch_copy[r] = p->copy ? (int8_t)set[pos + r] : (int8_t)-1;
    pos += p->copy ? nc : 0u;
    for (k = 0; k < 11u; k++) p->sw[k] = p->swing ? (rip_real)rip_get_f32(set + pos + 4u * k) : 0;
}

void rip_core_init(rip_core_t *s)
{
    int i;
    for (i = 0; i < RIP_MAX_NC; i++) s->x[i] = 0;
    s->turns = 0;
    s->mode = RIP_MODE_OFF;
    s->started = 0;
    s->why = RIP_WHY_NONE;
}

void rip_core_measure(const rip_params_t *p, int32_t theta_counts, int32_t alpha_counts,
                      rip_real *theta, rip_real *alpha, int32_t *turns)
{
    rip_real a = (rip_real)alpha_counts * p->alpha_step, fl;
    *theta = (rip_real)theta_counts * p->theta_step;
    *alpha = a;
    *turns = 0;
    if (!(-RIP_PI < a && a <= RIP_PI)) { /* wrap to (-pi, pi], as rip_dash.sim.angles.wrap */
        fl = RIP_FLOOR((RIP_PI - a) / RIP_TURN);
        *turns = (int32_t)fl;
        *alpha = a + RIP_TURN * fl;
    }
}

/* The modes (rip_dash.firmware.reference.Reference._modes). */
static void rip_core_modes(const rip_params_t *p, rip_core_t *s, rip_real alpha)
{
    uint8_t i, nc = p->nc;
    uint8_t off = p->swing ? RIP_MODE_SWING : RIP_MODE_OFF;
    if (!s->started)
        s->mode = RIP_FABS(alpha) < (p->swing ? p->catch_enter : p->catch_exit) ? RIP_MODE_BALANCE : off;
    if (s->mode == RIP_MODE_BALANCE) {
        if (RIP_FABS(alpha) > p->catch_exit) s->mode = off;
    } else if (RIP_FABS(alpha) < p->catch_enter) {
        s->mode = RIP_MODE_BALANCE; /* caught: the law's memory starts afresh */
        for (i = 0; i < nc; i++)
            if (p->reset[i]) s->x[i] = 0;
        for (i = 0; i < nc; i++)
            if (p->catch_copy[i] >= 0) s->x[i] = s->x[(uint8_t)p->catch_copy[i]];
    }
}

/* The energy swing-up on the state estimate (rip_dash.sim.kernel.swing_law) [V]. */
static rip_real rip_core_swing(const rip_params_t *p, const rip_core_t *s, const rip_real *y)
{
    rip_real xh[4], cal, e, acc;
    const rip_real *w = p->sw;
    uint8_t i;
    for (i = 0; i < 4u; i++) xh[i] = rip_dot(rip_dot(0, p->Ce[i], p->Ce_nz[i], s->x), p->De[i], p->De_nz[i], y);
    cal = RIP_COS(xh[1]);
    e = (rip_real)0.5 * w[0] * xh[3] * xh[3] - w[1] * cal * xh[2] * xh[3] +
        (rip_real)0.5 * w[2] * xh[2] * xh[2] + w[3] * (cal - (rip_real)1.0); /* [J] */
    acc = w[4] * (w[5] - e) * (xh[3] * cal >= 0 ? (rip_real)1.0 : -(rip_real)1.0); /* [rad/s^2] */
    if (acc < -w[6]) acc = -w[6];
    if (acc > w[6]) acc = w[6];
    acc = acc - w[7] * xh[0] - w[8] * xh[2];
    return (acc + w[10] * xh[2]) / w[9]; /* the servo model inverted [V] */
}

rip_real rip_core_step(const rip_params_t *p, rip_core_t *s, int32_t theta_counts, int32_t alpha_counts)
{
    rip_real y[2], u, n[RIP_MAX_NC], shift;
    uint8_t i, nc = p->nc; /* 8-bit indices: cheap on an AVR */
    int32_t m;
    if (s->mode == RIP_MODE_FAULT) return 0;
    rip_core_measure(p, theta_counts, alpha_counts, &y[0], &y[1], &m);
    if (RIP_FABS(y[0]) > p->theta_limit) {
        s->mode = RIP_MODE_FAULT;
        s->why = RIP_WHY_THETA;
        return 0;
    }
    if (!s->started) { /* the state at rest at the first measurement */
        for (i = 0; i < nc; i++) s->x[i] = rip_dot(0, p->G[i], 3u, y);
        s->turns = m;
    } else if (m != s->turns) { /* alpha's wrap changed: states carrying alpha follow */
        shift = RIP_TURN * (rip_real)(m - s->turns);
        for (i = 0; i < nc; i++) s->x[i] = s->x[i] + p->W[i] * shift;
        s->turns = m;
    }
    rip_core_modes(p, s, y[1]);
    s->started = 1;
    if (s->mode == RIP_MODE_BALANCE) {
        u = rip_dot(rip_dot(0, p->C, p->C_nz, s->x), p->D, p->D_nz, y);
    } else if (s->mode == RIP_MODE_SWING) {
        u = rip_core_swing(p, s, y);
    } else {
        u = 0;
    }
    if (!(u - u == 0)) { /* a NaN or an infinity */
        s->mode = RIP_MODE_FAULT;
        s->why = RIP_WHY_NONFINITE;
        return 0;
    }
    if (u < -p->vmax) u = -p->vmax;
    if (u > p->vmax) u = p->vmax;
    for (i = 0; i < nc; i++) n[i] = rip_dot(rip_dot(0, p->A[i], p->A_nz[i], s->x), p->B[i], p->B_nz[i], y) + p->E[i] * u;
    for (i = 0; i < nc; i++) s->x[i] = n[i];
    return u;
}

int rip_core_mode(const rip_core_t *s) { return s->mode; }
uint32_t rip_core_params_size(void) { return (uint32_t)sizeof(rip_params_t); }
uint32_t rip_core_state_size(void) { return (uint32_t)sizeof(rip_core_t); }
int rip_core_is_f32(void) { return (int)(sizeof(rip_real) == 4); }
