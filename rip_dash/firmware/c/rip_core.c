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

/* A float of the set is finite: its exponent's 8 bits (bits 30..23 of the little-endian word)
 * are not all ones. The same answer as v - v == 0 on the value, in integer work: an ATmega328P
 * has no FPU, and a set is checked at CTRL_COMMIT, inside a board's sample period. */
static int rip_finite_at(const uint8_t *p)
{
    return (p[3] & 0x7Fu) != 0x7Fu || (p[2] & 0x80u) == 0u;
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
        if (!rip_finite_at(set + 12u + 4u * i)) return RIP_SET_BAD;
    enter = rip_get_f32(set + 16);
    exitw = rip_get_f32(set + 20);
    if (!(rip_get_f32(set + 12) > 0.0f && enter > 0.0f && enter <= exitw)) return RIP_SET_BAD;
    if (rip_get_u32(set) == 0u || rip_get_u32(set + 4) < 2u || rip_get_u32(set + 8) < 2u)
        return RIP_SET_BAD;
    for (i = 0; i < floats; i++)
        if (!rip_finite_at(set + RIP_SET_HEAD + 4u * i)) return RIP_SET_BAD;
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
            if (!rip_finite_at(sw + 4u * i)) return RIP_SET_BAD;
        if (!(rip_get_f32(sw + 36) > 0.0f)) return RIP_SET_BAD; /* a_m: the motor's authority */
    }
    return RIP_SET_OK;
}

/* One f32 array of the set, rows x cols in row order from src, into dst (rows stride apart); bit
 * c of mask[r] set when element (r, c) is not zero (any bit but the sign's). Returns the bytes
 * after it. */
static const uint8_t *rip_load_rows(rip_real *dst, uint8_t stride, uint8_t rows, uint8_t cols, uint8_t *mask,
                                    const uint8_t *src)
{
    uint8_t r, c, m;
    for (r = 0; r < rows; r++, dst += stride) {
        for (c = 0, m = 0; c < cols; c++, src += 4) {
            dst[c] = (rip_real)rip_get_f32(src);
            if (src[0] | src[1] | src[2] | (src[3] & 0x7Fu)) m = (uint8_t)(m | (1u << c));
        }
        if (mask) mask[r] = m;
    }
    return src;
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


/* The masks come from the floats' bits, integer work only: a set is loaded at a sample
 * boundary, inside a board's sample period. The arrays in the set's order (docs/protocol.md): A
 * (nc x nc), B (nc x 2), C (nc), D (2), E (nc), Ce (4 x nc), De (4 x 2), G (nc x 2), W (nc). */
void rip_core_load(rip_params_t *p, const uint8_t *set, float theta_limit)
{
    uint8_t nc = set[24], r;
    const uint8_t *s = set + RIP_SET_HEAD;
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
    p->nc = nc;
    p->swing = (uint8_t)((set[25] & RIP_SET_SWING) != 0u);
    p->copy = (uint8_t)((set[25] & RIP_SET_COPY) != 0u);
    memset(p->A_nz, 0, sizeof p->A_nz);
    memset(p->B_nz, 0, sizeof p->B_nz);
    s = rip_load_rows(&p->A[0][0], RIP_MAX_NC, nc, nc, p->A_nz, s);
    s = rip_load_rows(&p->B[0][0], 2, nc, 2, p->B_nz, s);
    s = rip_load_rows(p->C, 0, 1, nc, &p->C_nz, s);
    s = rip_load_rows(p->D, 0, 1, 2, &p->D_nz, s);
    s = rip_load_rows(p->E, 0, 1, nc, 0, s);
    s = rip_load_rows(&p->Ce[0][0], RIP_MAX_NC, 4, nc, p->Ce_nz, s);
    s = rip_load_rows(&p->De[0][0], 2, 4, 2, p->De_nz, s);
    s = rip_load_rows(&p->G[0][0], 2, nc, 2, 0, s);
    s = rip_load_rows(p->W, 0, 1, nc, 0, s);
    for (r = 0; r < nc; r++) p->reset[r] = s[r];
    s += nc;
    for (r = 0; r < nc; r++) p->catch_copy[r] = p->copy ? (int8_t)s[r] : (int8_t)-1;
    s += p->copy ? nc : 0u;
    for (r = 0; r < 11u; r++) p->sw[r] = p->swing ? (rip_real)rip_get_f32(s + 4u * r) : 0;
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
