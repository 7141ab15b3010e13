/* rip_link.c: see rip_link.h. */
#include <string.h>
#include "rip_link.h"

/* CRC-16/CCITT-FALSE a byte at a time from a 256-entry table (the polynomial 0x1021's
 * remainders of b << 8): about 15 cycles a byte on an ATmega328P against 55 for the shifts, so a
 * 200-byte part fits beside a swing-up step. The table is in flash on AVR (512 bytes). */
#ifdef __AVR__
#include <avr/pgmspace.h>
#define RIP_FLASH PROGMEM
#define RIP_CRC_AT(i) pgm_read_word(&rip_crc_table[i])
#else
#define RIP_FLASH
#define RIP_CRC_AT(i) rip_crc_table[i]
#endif
static const uint16_t rip_crc_table[256] RIP_FLASH = {
    0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50a5, 0x60c6, 0x70e7,
    0x8108, 0x9129, 0xa14a, 0xb16b, 0xc18c, 0xd1ad, 0xe1ce, 0xf1ef,
    0x1231, 0x0210, 0x3273, 0x2252, 0x52b5, 0x4294, 0x72f7, 0x62d6,
    0x9339, 0x8318, 0xb37b, 0xa35a, 0xd3bd, 0xc39c, 0xf3ff, 0xe3de,
    0x2462, 0x3443, 0x0420, 0x1401, 0x64e6, 0x74c7, 0x44a4, 0x5485,
    0xa56a, 0xb54b, 0x8528, 0x9509, 0xe5ee, 0xf5cf, 0xc5ac, 0xd58d,
    0x3653, 0x2672, 0x1611, 0x0630, 0x76d7, 0x66f6, 0x5695, 0x46b4,
    0xb75b, 0xa77a, 0x9719, 0x8738, 0xf7df, 0xe7fe, 0xd79d, 0xc7bc,
    0x48c4, 0x58e5, 0x6886, 0x78a7, 0x0840, 0x1861, 0x2802, 0x3823,
    0xc9cc, 0xd9ed, 0xe98e, 0xf9af, 0x8948, 0x9969, 0xa90a, 0xb92b,
    0x5af5, 0x4ad4, 0x7ab7, 0x6a96, 0x1a71, 0x0a50, 0x3a33, 0x2a12,
    0xdbfd, 0xcbdc, 0xfbbf, 0xeb9e, 0x9b79, 0x8b58, 0xbb3b, 0xab1a,
    0x6ca6, 0x7c87, 0x4ce4, 0x5cc5, 0x2c22, 0x3c03, 0x0c60, 0x1c41,
    0xedae, 0xfd8f, 0xcdec, 0xddcd, 0xad2a, 0xbd0b, 0x8d68, 0x9d49,
    0x7e97, 0x6eb6, 0x5ed5, 0x4ef4, 0x3e13, 0x2e32, 0x1e51, 0x0e70,
    0xff9f, 0xefbe, 0xdfdd, 0xcffc, 0xbf1b, 0xaf3a, 0x9f59, 0x8f78,
    0x9188, 0x81a9, 0xb1ca, 0xa1eb, 0xd10c, 0xc12d, 0xf14e, 0xe16f,
    0x1080, 0x00a1, 0x30c2, 0x20e3, 0x5004, 0x4025, 0x7046, 0x6067,
    0x83b9, 0x9398, 0xa3fb, 0xb3da, 0xc33d, 0xd31c, 0xe37f, 0xf35e,
    0x02b1, 0x1290, 0x22f3, 0x32d2, 0x4235, 0x5214, 0x6277, 0x7256,
    0xb5ea, 0xa5cb, 0x95a8, 0x8589, 0xf56e, 0xe54f, 0xd52c, 0xc50d,
    0x34e2, 0x24c3, 0x14a0, 0x0481, 0x7466, 0x6447, 0x5424, 0x4405,
    0xa7db, 0xb7fa, 0x8799, 0x97b8, 0xe75f, 0xf77e, 0xc71d, 0xd73c,
    0x26d3, 0x36f2, 0x0691, 0x16b0, 0x6657, 0x7676, 0x4615, 0x5634,
    0xd94c, 0xc96d, 0xf90e, 0xe92f, 0x99c8, 0x89e9, 0xb98a, 0xa9ab,
    0x5844, 0x4865, 0x7806, 0x6827, 0x18c0, 0x08e1, 0x3882, 0x28a3,
    0xcb7d, 0xdb5c, 0xeb3f, 0xfb1e, 0x8bf9, 0x9bd8, 0xabbb, 0xbb9a,
    0x4a75, 0x5a54, 0x6a37, 0x7a16, 0x0af1, 0x1ad0, 0x2ab3, 0x3a92,
    0xfd2e, 0xed0f, 0xdd6c, 0xcd4d, 0xbdaa, 0xad8b, 0x9de8, 0x8dc9,
    0x7c26, 0x6c07, 0x5c64, 0x4c45, 0x3ca2, 0x2c83, 0x1ce0, 0x0cc1,
    0xef1f, 0xff3e, 0xcf5d, 0xdf7c, 0xaf9b, 0xbfba, 0x8fd9, 0x9ff8,
    0x6e17, 0x7e36, 0x4e55, 0x5e74, 0x2e93, 0x3eb2, 0x0ed1, 0x1ef0};

#define RIP_CRC_BYTE(crc, b) ((uint16_t)((uint16_t)((crc) << 8) ^ RIP_CRC_AT((uint8_t)(((crc) >> 8) ^ (b)))))

uint16_t rip_crc16(const uint8_t *data, uint32_t n, uint16_t crc)
{
    const uint8_t *end = data + n;
    while (data != end) crc = RIP_CRC_BYTE(crc, *data++);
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

/* Pointers, not 32-bit indices: a byte costs a few cycles on an 8-bit CPU (a 200-byte part is
 * decoded beside a board's sample). Nothing is written past the block that proves the input bad. */
int32_t rip_cobs_decode(const uint8_t *in, uint32_t n, uint8_t *out, uint32_t cap)
{
    const uint8_t *end = in + n;
    uint8_t *o = out, *oend = out + cap, b, k;
    while (in != end) {
        b = (uint8_t)(*in++ - 1u); /* the code less 1: b bytes, then a zero unless b is 254 or the end */
        if (b == 255u || (size_t)(end - in) < b || (size_t)(oend - o) < b) return -1;
        for (k = b; k; k--) {
            if (*in == 0) return -1;
            *o++ = *in++;
        }
        if (b != 254u && in != end) {
            if (o == oend) return -1;
            *o++ = 0;
        }
    }
    return (int32_t)(o - out);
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
    dec->crc = 0xFFFFu;
}

/* Since the last delimiter: nothing. */
static void rip_decoder_reset(rip_decoder_t *dec)
{
    dec->enc = dec->len = 0;
    dec->left = dec->zero = 0;
    dec->crc = 0xFFFFu;
}

/* One decoded byte; the one two before it goes into the CRC (the last two are the frame's CRC). */
static void rip_decoder_put(rip_decoder_t *dec, uint8_t b)
{
    if (dec->len >= 2u) dec->crc = RIP_CRC_BYTE(dec->crc, dec->buf[dec->len - 2u]);
    dec->buf[dec->len++] = b;
}

#ifdef __GNUC__ /* keep rip_decoder_byte's per-byte path small: a frame's work is called */
__attribute__((noinline))
#endif
static int rip_decoder_frame(rip_decoder_t *dec, rip_frame_t *f)
{
    const uint8_t *raw = dec->buf;
    uint16_t n = dec->len;
    if (dec->left != 0 || n < RIP_LINK_MIN_FRAME || n > RIP_LINK_MAX_FRAME) { /* a block cut short */
        dec->bad_frames++;
        return 0;
    }
    if (rip_get_u16(raw + n - 2) != dec->crc) {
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
        if (dec->enc >= sizeof dec->buf) {
            dec->overflow = 1;
            rip_decoder_reset(dec);
            return 0;
        }
        dec->enc++;
        if (dec->left) { /* a byte of the block */
            dec->left--;
            rip_decoder_put(dec, byte);
        } else { /* a code: the zero the last block owes, then code - 1 bytes */
            if (dec->zero) rip_decoder_put(dec, 0);
            dec->left = (uint8_t)(byte - 1u);
            dec->zero = byte != 255u;
        }
        return 0;
    }
    if (dec->overflow) {
        dec->overflow = 0;
        dec->bad_frames++;
        return 0;
    }
    if (dec->enc == 0) return 0; /* back-to-back delimiters: a resync, not a frame */
    ok = rip_decoder_frame(dec, f);
    rip_decoder_reset(dec);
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
