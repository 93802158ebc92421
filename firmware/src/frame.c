#include "navhd/frame.h"

#include <string.h>

#include "navhd/cobs.h"
#include "navhd/crc32.h"

void navhd_frame_decoder_init(navhd_frame_decoder_t *dec)
{
    memset(dec, 0, sizeof *dec);
}

/* The wire is little-endian, like every target (msgs.c refuses to build otherwise), so the
 * length and CRC fields are copied as they are: one load or store each on the M4. */
static uint32_t get_u32(const uint8_t *p)
{
    uint32_t v;
    __builtin_memcpy(&v, p, sizeof v); /* -ffreestanding: the builtin, one load */
    return v;
}

static navhd_status_t parse(navhd_frame_decoder_t *dec, navhd_msg_t *msg)
{
    size_t raw_len = 0;
    navhd_status_t st = navhd_cobs_decode(dec->buf, dec->len, dec->buf, sizeof dec->buf,
                                          &raw_len);
    if (st != NAVHD_OK) return NAVHD_ERR_TRUNCATED;
    if (raw_len < NAVHD_FRAME_HEADER + NAVHD_FRAME_TRAILER) return NAVHD_ERR_TRUNCATED;
    const uint8_t *raw = dec->buf;
    size_t body = raw_len - NAVHD_FRAME_TRAILER;
    if (navhd_crc32_update(0, raw, body) != get_u32(raw + body)) return NAVHD_ERR_BAD_CRC;
    uint16_t len;
    __builtin_memcpy(&len, raw + 2, sizeof len);
    if (len > NAVHD_MSG_MAX_PAYLOAD) return NAVHD_ERR_BAD_LENGTH;
    if (len > body - NAVHD_FRAME_HEADER) return NAVHD_ERR_TRUNCATED;
    if (len < body - NAVHD_FRAME_HEADER) return NAVHD_ERR_BAD_LENGTH;
    st = navhd_msg_decode(raw[0], msg, raw + NAVHD_FRAME_HEADER, len);
    if (st != NAVHD_OK) return st;
    dec->type = raw[0];
    dec->seq = raw[1];
    return NAVHD_OK;
}

navhd_status_t navhd_frame_feed(navhd_frame_decoder_t *dec, uint8_t byte, navhd_msg_t *msg)
{
    if (byte != 0) {
        if (dec->len < sizeof dec->buf) {
            dec->buf[dec->len++] = byte;
        } else {
            dec->overflow = 1;
        }
        return NAVHD_PENDING;
    }
    navhd_status_t st;
    if (dec->overflow) {
        st = NAVHD_ERR_OVERSIZE;
    } else if (dec->len == 0) {
        return NAVHD_PENDING; /* back-to-back delimiters: resynchronisation, not an error */
    } else {
        st = parse(dec, msg);
    }
    dec->len = 0;
    dec->overflow = 0;
    dec->counts[st]++;
    return st;
}

navhd_status_t navhd_frame_encode(uint8_t type, uint8_t seq, const navhd_msg_t *msg,
                                  uint8_t *out, size_t cap, size_t *out_len)
{
    uint8_t raw[NAVHD_FRAME_MAX_RAW];
    size_t len = 0;
    navhd_status_t st = navhd_msg_encode(type, msg, raw + NAVHD_FRAME_HEADER,
                                         NAVHD_MSG_MAX_PAYLOAD, &len);
    if (st != NAVHD_OK) return st;
    raw[0] = type;
    raw[1] = seq;
    uint16_t len16 = (uint16_t)len; /* <= NAVHD_MSG_MAX_PAYLOAD */
    __builtin_memcpy(raw + 2, &len16, sizeof len16);
    size_t body = NAVHD_FRAME_HEADER + len;
    uint32_t crc = navhd_crc32_update(0, raw, body);
    __builtin_memcpy(raw + body, &crc, sizeof crc);
    size_t enc = 0;
    if (cap < 1u) return NAVHD_ERR_NO_SPACE;
    st = navhd_cobs_encode(raw, body + NAVHD_FRAME_TRAILER, out, cap - 1u, &enc);
    if (st != NAVHD_OK) return st;
    out[enc] = 0;
    *out_len = enc + 1u;
    return NAVHD_OK;
}
