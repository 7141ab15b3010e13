/* rip_device.c: see rip_device.h; the behaviour is docs/protocol.md's. */
#include <string.h>
#include "rip_device.h"

#define RIP_TURN_D 6.283185307179586
#ifdef __GNUC__ /* keep the per-byte path of rip_device_rx small: a frame's work is called */
#define RIP_NOINLINE __attribute__((noinline))
#else
#define RIP_NOINLINE
#endif

/* Frames are encoded straight into the transmit queue (no frame buffer on the stack). */
static void rip_queue(rip_device_t *d, uint8_t type, const uint8_t *body, uint32_t n, uint32_t now_us)
{
    uint16_t seq = d->tx_seq++; /* a dropped frame shows the host a gap in seq */
    if ((uint32_t)d->tx_len + n + RIP_LINK_MIN_FRAME + 2u > RIP_TXQ) {
        d->count.tx_dropped++;
        return;
    }
    d->tx_len = (uint16_t)(d->tx_len + rip_frame_encode(RIP_LINK_VERSION, type, seq, now_us, body, n,
                                                        d->txq + d->tx_len));
}

static void rip_ack(rip_device_t *d, uint8_t of_type, uint16_t of_seq, uint32_t now_us)
{
    uint8_t b[3];
    b[0] = of_type;
    rip_put_u16(b + 1, of_seq);
    rip_queue(d, RIP_MSG_ACK, b, 3, now_us);
}

static void rip_nak(rip_device_t *d, uint8_t of_type, uint16_t of_seq, uint8_t reason, uint32_t now_us)
{
    uint8_t b[4];
    b[0] = of_type;
    rip_put_u16(b + 1, of_seq);
    b[3] = reason;
    d->count.naks++;
    rip_queue(d, RIP_MSG_NAK, b, 4, now_us);
}

static void rip_info(rip_device_t *d, uint32_t now_us)
{
    uint8_t b[30];
    const rip_device_config_t *c = &d->cfg;
    b[0] = c->fw_major;
    b[1] = c->fw_minor;
    rip_put_u16(b + 2, (uint16_t)(d->loaded ? 1u : 0u));
    rip_put_u32(b + 4, c->ts_us);
    rip_put_u32(b + 8, c->counts_theta);
    rip_put_u32(b + 12, c->counts_alpha);
    rip_put_f32(b + 16, c->vmax);
    rip_put_f32(b + 20, c->theta_limit);
    rip_put_u16(b + 24, c->watchdog_ms);
    b[26] = c->max_nc;
    b[27] = 0;
    rip_put_u16(b + 28, c->ol_capacity);
    rip_queue(d, RIP_MSG_INFO, b, 30, now_us);
}

static void rip_telemetry(rip_device_t *d, int32_t theta_counts, int32_t alpha_counts, uint32_t now_us)
{
    uint8_t b[20];
    rip_put_u32(b, (uint32_t)theta_counts);
    rip_put_u32(b + 4, (uint32_t)alpha_counts);
    rip_put_f32(b + 8, d->volts);
    b[12] = (uint8_t)rip_device_mode(d);
    b[13] = d->faults;
    rip_put_u16(b + 14, (uint16_t)d->count.overruns);
    rip_put_u16(b + 16, d->ol_left);
    rip_put_u16(b + 18, d->ack_seq);
    rip_queue(d, RIP_MSG_TELEMETRY, b, 20, now_us);
}

static void rip_ol_clear(rip_device_t *d)
{
    d->ol_head = 0;
    d->ol_left = 0;
    d->ol_next = 0;
}

static void rip_fault(rip_device_t *d, uint8_t bits)
{
    d->faults |= bits;
    d->armed = 0;
    d->volts = 0.0f;
}

void rip_device_init(rip_device_t *d, const rip_device_config_t *cfg)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    if (d->cfg.max_nc > RIP_MAX_NC) d->cfg.max_nc = RIP_MAX_NC;
    if (d->cfg.ol_capacity > RIP_OL_MAX) d->cfg.ol_capacity = RIP_OL_MAX;
    rip_decoder_init(&d->dec);
    rip_core_init(&d->core);
}

/* Both encoders within RIP_REST_COUNTS over the last RIP_REST_N samples. */
static int rip_at_rest(const rip_device_t *d)
{
    int32_t lo[2], hi[2];
    uint32_t i, k;
    if (d->rest_n < RIP_REST_N) return 0;
    for (k = 0; k < 2u; k++) {
        lo[k] = hi[k] = d->rest[0][k];
        for (i = 1; i < RIP_REST_N; i++) {
            if (d->rest[i][k] < lo[k]) lo[k] = d->rest[i][k];
            if (d->rest[i][k] > hi[k]) hi[k] = d->rest[i][k];
        }
        if ((int64_t)hi[k] - lo[k] > RIP_REST_COUNTS) return 0;
    }
    return 1;
}

/* The last sample's alpha inside the controller's catch window. */
static int rip_in_window(const rip_device_t *d)
{
    const int32_t *last = d->rest[(d->rest_i + RIP_REST_N - 1u) % RIP_REST_N];
    rip_real theta, alpha;
    int32_t m;
    rip_core_measure(&d->params, last[0], last[1], &theta, &alpha, &m);
    return alpha < d->params.catch_enter && -alpha < d->params.catch_enter;
}

static uint8_t rip_arm(rip_device_t *d, uint8_t what)
{
    if (d->faults) return RIP_NAK_FAULTED;
    if (d->armed) return RIP_NAK_ARMED;
    if (what == 0) {
        if (!d->loaded) return RIP_NAK_NO_CONTROLLER;
        if (!rip_at_rest(d) || (!d->params.swing && !rip_in_window(d))) return RIP_NAK_NOT_AT_REST;
        rip_core_init(&d->core);
    } else if (what == 1) {
        if (d->ol_left == 0) return RIP_NAK_OL_EMPTY;
        if (!rip_at_rest(d)) return RIP_NAK_NOT_AT_REST;
    } else {
        return RIP_NAK_SET_BAD;
    }
    d->armed = (uint8_t)(1u + what);
    return 0;
}

static uint8_t rip_ctrl_begin(rip_device_t *d, const uint8_t *b)
{
    uint16_t total = rip_get_u16(b);
    if (d->set_pending) return RIP_NAK_SET_BAD; /* wait for the commit's ACK */
    d->set_begun = 0;                           /* any set in progress is discarded */
    if (total > RIP_SET_LENGTH(d->cfg.max_nc, 3u)) return RIP_NAK_SET_TOO_BIG;
    if (total < RIP_SET_HEAD) return RIP_NAK_SET_BAD;
    d->set_begun = 1;
    d->set_total = total;
    d->set_crc = rip_get_u16(b + 2);
    d->set_filled = 0;
    d->set_crc_run = 0xFFFFu;
    return 0;
}

static uint8_t rip_ctrl_part(rip_device_t *d, const uint8_t *b, uint32_t n)
{
    uint32_t off = rip_get_u16(b), len = n - 2u, from = d->set_filled;
    if (!d->set_begun || d->set_pending) return RIP_NAK_SET_BAD;
    if (off > d->set_filled || off + len > d->set_total) return RIP_NAK_SET_BAD; /* a gap, or past the end */
    /* bytes already received written again (a host resending a part): the same bytes keep the
     * running CRC; other bytes make it start again from the set's first byte */
    if (off < d->set_filled && memcmp(d->set + off, b + 2, off + len < d->set_filled ? len : d->set_filled - off))
        from = 0;
    memcpy(d->set + off, b + 2, len);
    if (off + len > d->set_filled) d->set_filled = (uint16_t)(off + len);
    if (from == 0) d->set_crc_run = 0xFFFFu;
    d->set_crc_run = rip_crc16(d->set + from, d->set_filled - from, d->set_crc_run);
    return 0;
}

/* The checks of a received set of total bytes in d->set: 0 or the NAK reason. */
static uint8_t rip_set_check(const rip_device_t *d, uint32_t total)
{
    int ok = rip_core_check(d->set, total, d->cfg.max_nc);
    if (ok == RIP_SET_TOO_BIG) return RIP_NAK_SET_TOO_BIG;
    if (ok != RIP_SET_OK) return RIP_NAK_SET_BAD;
    if (rip_get_u32(d->set) != d->cfg.ts_us) return RIP_NAK_SET_TS;
    if (rip_get_u32(d->set + 4) != d->cfg.counts_theta || rip_get_u32(d->set + 8) != d->cfg.counts_alpha)
        return RIP_NAK_SET_COUNTS;
    if (rip_get_f32(d->set + 12) != d->cfg.vmax) return RIP_NAK_SET_VMAX;
    return 0;
}

static uint8_t rip_ctrl_commit(rip_device_t *d, uint16_t seq)
{
    uint8_t r;
    if (!d->set_begun || d->set_pending) return RIP_NAK_SET_BAD;
    d->set_begun = 0; /* a refused set is gone: the host begins again */
    if (d->set_filled != d->set_total || d->set_crc_run != d->set_crc)
        return RIP_NAK_SET_CRC;
    r = rip_set_check(d, d->set_total);
    if (r) return r;
    d->set_begun = 1;
    d->set_pending = 1; /* applied at the next sample boundary, then ACKed */
    d->commit_seq = seq;
    return 0;
}

int rip_device_load(rip_device_t *d, const uint8_t *set, uint32_t n)
{
    uint8_t r;
    if (n > RIP_SET_MAX) return RIP_NAK_SET_TOO_BIG;
    if (set != d->set) memcpy(d->set, set, n);
    d->set_begun = 0;
    d->set_pending = 0;
    r = rip_set_check(d, n);
    if (r) return r;
    rip_core_load(&d->params, d->set, d->cfg.theta_limit);
    rip_core_init(&d->core);
    d->loaded = 1;
    return 0;
}

static uint8_t rip_ol_data(rip_device_t *d, const uint8_t *b, uint32_t n)
{
    uint32_t index = rip_get_u32(b), k = (n - 4u) / 4u, i, at;
    if (index != d->ol_next || k > (uint32_t)d->cfg.ol_capacity - d->ol_left) return RIP_NAK_OL_ORDER;
    at = ((uint32_t)d->ol_head + d->ol_left) % d->cfg.ol_capacity;
    for (i = 0; i < k; i++) {
        d->ol[at] = rip_get_f32(b + 4u + 4u * i);
        at = at + 1u == d->cfg.ol_capacity ? 0u : at + 1u;
    }
    d->ol_left = (uint16_t)(d->ol_left + k);
    d->ol_next += k;
    return 0;
}

/* 1 when the body's length n fits the type; 0 if not; -1 for a type the device does not take. */
static int rip_length_ok(uint8_t type, uint32_t n)
{
    switch (type) {
    case RIP_MSG_HELLO: case RIP_MSG_HEARTBEAT: case RIP_MSG_DISARM: case RIP_MSG_STOP:
    case RIP_MSG_CTRL_COMMIT: return n == 0u;
    case RIP_MSG_ARM: return n == 1u;
    case RIP_MSG_CTRL_BEGIN: return n == 4u;
    case RIP_MSG_CTRL_PART: return n >= 3u && n <= 202u;
    case RIP_MSG_OL_DATA: return n >= 8u && n <= 196u && n % 4u == 0u;
    default: return -1;
    }
}

static void rip_dispatch(rip_device_t *d, const rip_frame_t *f, uint32_t now_us)
{
    uint8_t r = 0;
    switch (f->type) {
    case RIP_MSG_HELLO: d->hello = 1; rip_info(d, now_us); return;
    case RIP_MSG_HEARTBEAT: return;
    case RIP_MSG_ARM: r = rip_arm(d, f->body[0]); break;
    case RIP_MSG_DISARM:
        d->armed = 0;
        d->faults = 0;
        d->volts = 0.0f;
        rip_ol_clear(d);
        rip_core_init(&d->core);
        break;
    case RIP_MSG_STOP:
        d->armed = 0;
        d->volts = 0.0f;
        rip_ol_clear(d);
        break;
    case RIP_MSG_CTRL_BEGIN: r = rip_ctrl_begin(d, f->body); break;
    case RIP_MSG_CTRL_PART: r = rip_ctrl_part(d, f->body, f->n); break;
    case RIP_MSG_CTRL_COMMIT:
        r = rip_ctrl_commit(d, f->seq);
        if (r == 0) return; /* ACKed when applied */
        break;
    default: r = rip_ol_data(d, f->body, f->n); break; /* RIP_MSG_OL_DATA */
    }
    if (r) rip_nak(d, f->type, f->seq, r, now_us);
    else rip_ack(d, f->type, f->seq, now_us);
}

static RIP_NOINLINE void rip_frame(rip_device_t *d, const rip_frame_t *f, uint32_t now_us)
{
    int ok;
    uint16_t gap;
    if (f->version != RIP_LINK_VERSION) {
        d->count.version_errors++;
        rip_nak(d, f->type, f->seq, RIP_NAK_VERSION, now_us);
        return;
    }
    ok = rip_length_ok(f->type, f->n);
    if (ok < 0) {
        d->count.type_errors++;
        rip_nak(d, f->type, f->seq, RIP_NAK_TYPE, now_us);
        return;
    }
    if (!ok) {
        d->count.length_errors++;
        rip_nak(d, f->type, f->seq, RIP_NAK_LENGTH, now_us);
        return;
    }
    d->count.frames++;
    if (d->have_seq) {
        gap = (uint16_t)(f->seq - d->last_seq - 1u);
        if (gap < 0x8000u) d->count.lost += gap; /* a larger gap: a repeat or a restarted host */
    }
    d->have_seq = 1;
    d->last_seq = f->seq;
    d->ack_seq = f->seq;
    d->last_rx_us = now_us;
    rip_dispatch(d, f, now_us);
}

void rip_device_rx(rip_device_t *d, const uint8_t *bytes, uint32_t n, uint32_t now_us)
{
    rip_frame_t f;
    uint32_t i;
    for (i = 0; i < n; i++)
        if (rip_decoder_byte(&d->dec, bytes[i], &f)) rip_frame(d, &f, now_us);
    d->count.bad_frames = d->dec.bad_frames;
    d->count.crc_errors = d->dec.crc_errors;
}

/* A committed set takes effect at the sample boundary; same nc while armed: bumpless. */
static void rip_apply_set(rip_device_t *d, uint32_t now_us)
{
    uint8_t old_nc = d->loaded ? d->params.nc : 0u;
    rip_core_load(&d->params, d->set, d->cfg.theta_limit);
    if (d->params.nc != old_nc) rip_core_init(&d->core);
    d->loaded = 1;
    d->set_pending = 0;
    d->set_begun = 0;
    rip_ack(d, RIP_MSG_CTRL_COMMIT, d->commit_seq, now_us);
}

/* The open-loop buffer's next voltage, or the end of the experiment. */
static float rip_open_loop(rip_device_t *d, int32_t theta_counts)
{
    float theta = (float)theta_counts * (float)(RIP_TURN_D / (double)d->cfg.counts_theta), u;
    if (theta > d->cfg.theta_limit || -theta > d->cfg.theta_limit) {
        rip_fault(d, RIP_FAULT_THETA_LIMIT);
        return 0.0f;
    }
    if (d->ol_left == 0) { /* the experiment is over: 0 V, OFF */
        d->armed = 0;
        rip_ol_clear(d);
        return 0.0f;
    }
    u = d->ol[d->ol_head];
    d->ol_head = (uint16_t)(d->ol_head + 1u == d->cfg.ol_capacity ? 0u : d->ol_head + 1u);
    d->ol_left--;
    if (!(u - u == 0.0f)) {
        rip_fault(d, RIP_FAULT_NONFINITE);
        return 0.0f;
    }
    return u;
}

float rip_device_step(rip_device_t *d, int32_t theta_counts, int32_t alpha_counts, uint32_t now_us)
{
    float u = 0.0f;
    d->rest[d->rest_i][0] = theta_counts;
    d->rest[d->rest_i][1] = alpha_counts;
    d->rest_i = (uint8_t)((d->rest_i + 1u) % RIP_REST_N);
    if (d->rest_n < RIP_REST_N) d->rest_n++;
    if (d->set_pending) rip_apply_set(d, now_us);
    if (d->armed && (uint32_t)(now_us - d->last_rx_us) > (uint32_t)d->cfg.watchdog_ms * 1000u)
        rip_fault(d, RIP_FAULT_WATCHDOG);
    if (d->armed == 1u) {
        u = (float)rip_core_step(&d->params, &d->core, theta_counts, alpha_counts);
        if (d->core.mode == RIP_MODE_FAULT)
            rip_fault(d, d->core.why == RIP_WHY_THETA ? RIP_FAULT_THETA_LIMIT : RIP_FAULT_NONFINITE);
    } else if (d->armed == 2u) {
        u = rip_open_loop(d, theta_counts);
    }
    if (!d->armed || d->faults) u = 0.0f;
    if (u > d->cfg.vmax) u = d->cfg.vmax;
    if (u < -d->cfg.vmax) u = -d->cfg.vmax;
    d->volts = u;
    if (d->hello) rip_telemetry(d, theta_counts, alpha_counts, now_us);
    return u;
}

void rip_device_missed_deadline(rip_device_t *d)
{
    d->count.overruns++;
    if (d->armed) rip_fault(d, RIP_FAULT_OVERRUN);
}

uint32_t rip_device_tx(rip_device_t *d, uint8_t *out, uint32_t cap)
{
    uint32_t n = d->tx_len < cap ? d->tx_len : cap;
    memcpy(out, d->txq, n);
    memmove(d->txq, d->txq + n, d->tx_len - n);
    d->tx_len = (uint16_t)(d->tx_len - n);
    return n;
}

int rip_device_mode(const rip_device_t *d)
{
    if (d->faults) return RIP_MODE_FAULT;
    if (d->armed == 2u) return RIP_DEV_OPEN_LOOP;
    if (d->armed == 1u) return d->core.mode;
    return RIP_MODE_OFF;
}

int rip_device_faults(const rip_device_t *d) { return d->faults; }
uint32_t rip_device_size(void) { return (uint32_t)sizeof(rip_device_t); }
uint32_t rip_device_config_size(void) { return (uint32_t)sizeof(rip_device_config_t); }
void rip_device_counters(const rip_device_t *d, rip_device_counters_t *out) { *out = d->count; }
uint32_t rip_device_ol_left(const rip_device_t *d) { return d->ol_left; }
int rip_device_loaded(const rip_device_t *d) { return d->loaded; }
