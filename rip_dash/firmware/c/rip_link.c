/* rip_link.c: see rip_link.h. */
#include <string.h>
#include "rip_link.h"

/* CRC-16/CCITT-FALSE without a table (the polynomial 0x1021's shifts, a byte at a time): no
 * RAM, a few operations a byte on 8-bit CPUs. */
uint16_t rip_crc16(const uint8_t *data, uint32_t n, uint16_t crc)
{
    uint8_t x;
    while (n--) {
        x = (uint8_t)((crc >> 8) ^ *data++);
        x ^= (uint8_t)(x >> 4);
        crc = (uint16_t)((crc << 8) ^ ((uint16_t)x << 12) ^ ((uint16_t)x << 5) ^ x);
    }
    return crc;
}

uint32_t rip_cobs_encode(const uint8_t *in, uint32_t n, uint8_t *out)
{
    uint32_t i = 0, j, k, o = 0;
    for (;;) {
        j = i;
        while (j < n && in[j] != 0 && j - i < 254u) j++;
        out[o++] = (uint8_t)(j - i + 1u);
        for (k = i; k < j; k++) out[o++] = in[k];
        if (j >= n) return o;
        i = (j - i == 254u) ? j : j + 1u; /* a full block stands for no zero */
    }
}

int32_t rip_cobs_decode(const uint8_t *in, uint32_t n, uint8_t *out, uint32_t cap)
{
    uint32_t i = 0, o = 0, end, k;
    while (i < n) {
        uint8_t code = in[i];
        end = i + code;
        if (code == 0 || end > n) return -1;
        for (k = i + 1u; k < end; k++) {
            if (in[k] == 0 || o >= cap) return -1;
            out[o++] = in[k];
        }
        i = end;
        if (code != 255u && i < n) {
            if (o >= cap) return -1;
            out[o++] = 0;
        }
    }
    return (int32_t)o;
}

uint32_t rip_frame_encode(uint8_t version, uint8_t type, uint16_t seq, uint32_t t_us,
                          const uint8_t *body, uint32_t n, uint8_t *out)
{
    /* The frame is written at out + 1 and COBS-encoded in place: with at most 254 bytes there is
     * one block per zero, each zero replaced by the length to the next (out[0] the first). */
    uint8_t *raw = out + 1;
    uint16_t len = (uint16_t)(RIP_LINK_HEADER + n + 2u), last = 0, i;
    if (n > RIP_LINK_MAX_BODY) return 0;
    raw[0] = version;
    raw[1] = type;
    rip_put_u16(raw + 2, seq);
    rip_put_u32(raw + 4, t_us);
    for (i = 0; i < n; i++) raw[RIP_LINK_HEADER + i] = body[i]; /* n <= 244 */
    rip_put_u16(raw + RIP_LINK_HEADER + n, rip_crc16(raw, RIP_LINK_HEADER + n, 0xFFFFu));
    for (i = 1; i <= len; i++)
        if (out[i] == 0) {
            out[last] = (uint8_t)(i - last);
            last = i;
        }
    out[last] = (uint8_t)(len + 1u - last);
    out[len + 1u] = 0;
    return len + 2u;
}

void rip_decoder_init(rip_decoder_t *dec)
{
    memset(dec, 0, sizeof *dec);
}

#ifdef __GNUC__ /* keep rip_decoder_byte's per-byte path small: a frame's work is called */
__attribute__((noinline))
#endif
static int rip_decoder_frame(rip_decoder_t *dec, rip_frame_t *f)
{
    /* in place: COBS never writes ahead of what it reads */
    int32_t n = rip_cobs_decode(dec->buf, dec->len, dec->buf, sizeof dec->buf);
    const uint8_t *raw = dec->buf;
    uint16_t crc;
    if (n < (int32_t)RIP_LINK_MIN_FRAME || n > (int32_t)RIP_LINK_MAX_FRAME) {
        dec->bad_frames++;
        return 0;
    }
    crc = rip_get_u16(raw + n - 2);
    if (crc != rip_crc16(raw, (uint32_t)n - 2u, 0xFFFFu)) {
        dec->crc_errors++;
        return 0;
    }
    dec->frames++;
    f->version = raw[0];
    f->type = raw[1];
    f->seq = rip_get_u16(raw + 2);
    f->t_us = rip_get_u32(raw + 4);
    f->body = raw + RIP_LINK_HEADER;
    f->n = (uint32_t)n - RIP_LINK_MIN_FRAME;
    return 1;
}

int rip_decoder_byte(rip_decoder_t *dec, uint8_t byte, rip_frame_t *f)
{
    int ok;
    if (byte != 0) {
        if (dec->overflow) return 0; /* longer than any frame: dropped up to the next 0x00 */
        if (dec->len >= sizeof dec->buf) {
            dec->overflow = 1;
            dec->len = 0;
            return 0;
        }
        dec->buf[dec->len++] = byte;
        return 0;
    }
    if (dec->overflow) {
        dec->overflow = 0;
        dec->bad_frames++;
        return 0;
    }
    if (dec->len == 0) return 0; /* back-to-back delimiters: a resync, not a frame */
    ok = rip_decoder_frame(dec, f);
    dec->len = 0;
    return ok;
}

void rip_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

void rip_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
}

void rip_put_f32(uint8_t *p, float v)
{
    uint32_t u;
    memcpy(&u, &v, 4);
    rip_put_u32(p, u);
}

uint16_t rip_get_u16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}

uint32_t rip_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

float rip_get_f32(const uint8_t *p)
{
    uint32_t u = rip_get_u32(p);
    float v;
    memcpy(&v, &u, 4);
    return v;
}

uint32_t rip_decoder_size(void) { return (uint32_t)sizeof(rip_decoder_t); }
