/* test_util.h - test-side helpers that are independent of the firmware sources:
 * a reference CRC-16/CCITT-FALSE (bit by bit), a reference COBS encoder/decoder
 * written from the Cheshire & Baker description, the golden-vector file reader,
 * and small byte/float helpers. Nothing here calls firmware code. */
#ifndef TEST_UTIL_H
#define TEST_UTIL_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <algorithm>
#include <string>
#include <vector>

namespace tu {

typedef std::vector<uint8_t> bytes;

/* CRC-16/CCITT-FALSE, MSB first, bit by bit (the definition, not a table). */
inline uint16_t ref_crc16(const uint8_t *d, size_t n) {
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)(d[i] << 8);
        for (int b = 0; b < 8; b++) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

/* COBS: split at each zero; each block is (len+1) then the non-zero bytes; a block of 254
 * non-zero bytes gets code 0xFF and no implied zero. */
inline bytes ref_cobs_encode(const bytes &in) {
    bytes out;
    size_t code_pos = 0;
    out.push_back(0);
    uint8_t code = 1;
    for (size_t i = 0; i < in.size(); i++) {
        if (in[i] == 0) {
            out[code_pos] = code;
            code_pos = out.size();
            out.push_back(0);
            code = 1;
        } else {
            out.push_back(in[i]);
            code++;
            if (code == 0xFF) {
                out[code_pos] = code;
                code_pos = out.size();
                out.push_back(0);
                code = 1;
                if (i + 1 == in.size()) { /* ended exactly on a full block: no extra code byte */
                    out.pop_back();
                    return out;
                }
            }
        }
    }
    out[code_pos] = code;
    return out;
}

inline bool ref_cobs_decode(const bytes &in, bytes *out) {
    out->clear();
    size_t i = 0;
    while (i < in.size()) {
        uint8_t code = in[i];
        if (code == 0 || i + code > in.size()) return false;
        for (size_t k = 1; k < code; k++) {
            if (in[i + k] == 0) return false;
            out->push_back(in[i + k]);
        }
        i += code;
        if (code != 0xFF && i < in.size()) out->push_back(0);
    }
    return true;
}

inline bytes ref_frame(uint8_t type, uint8_t seq, const bytes &payload) {
    bytes raw;
    raw.push_back(type);
    raw.push_back(seq);
    raw.insert(raw.end(), payload.begin(), payload.end());
    uint16_t crc = ref_crc16(raw.data(), raw.size());
    raw.push_back((uint8_t)(crc & 0xFF));
    raw.push_back((uint8_t)(crc >> 8));
    bytes w = ref_cobs_encode(raw);
    w.push_back(0);
    return w;
}

struct rframe {
    uint8_t type, seq;
    bytes payload;
};

/* Splits a byte stream at 0x00 and returns every frame that decodes and passes its CRC.
 * *bad counts pieces that did not. */
inline std::vector<rframe> ref_parse(const bytes &stream, int *bad = nullptr) {
    std::vector<rframe> frames;
    bytes cur;
    for (uint8_t b : stream) {
        if (b != 0) {
            cur.push_back(b);
            continue;
        }
        if (cur.empty()) continue;
        bytes raw;
        bool ok = ref_cobs_decode(cur, &raw) && raw.size() >= 4 &&
                  ref_crc16(raw.data(), raw.size() - 2) == (uint16_t)(raw[raw.size() - 2] | (raw[raw.size() - 1] << 8));
        if (ok) {
            rframe f;
            f.type = raw[0];
            f.seq = raw[1];
            f.payload.assign(raw.begin() + 2, raw.end() - 2);
            frames.push_back(f);
        } else if (bad) {
            (*bad)++;
        }
        cur.clear();
    }
    return frames;
}

inline bytes from_hex(const std::string &h) {
    bytes b;
    if (h == "-") return b;
    for (size_t i = 0; i + 1 < h.size(); i += 2) b.push_back((uint8_t)strtoul(h.substr(i, 2).c_str(), nullptr, 16));
    return b;
}

inline std::string to_hex(const uint8_t *d, size_t n) {
    std::string s;
    char t[3];
    for (size_t i = 0; i < n; i++) {
        snprintf(t, sizeof t, "%02x", d[i]);
        s += t;
    }
    return s;
}
inline std::string to_hex(const bytes &b) { return to_hex(b.data(), b.size()); }

inline uint32_t f2u(float f) {
    uint32_t u;
    memcpy(&u, &f, 4);
    return u;
}
inline float u2f(uint32_t u) {
    float f;
    memcpy(&f, &u, 4);
    return f;
}
inline void put_u16(bytes &b, uint16_t v) {
    b.push_back((uint8_t)v);
    b.push_back((uint8_t)(v >> 8));
}
inline void put_u32(bytes &b, uint32_t v) {
    for (int i = 0; i < 4; i++) b.push_back((uint8_t)(v >> (8 * i)));
}
inline uint16_t get_u16(const bytes &b, size_t o) { return (uint16_t)(b.at(o) | (b.at(o + 1) << 8)); }
inline uint32_t get_u32(const bytes &b, size_t o) {
    return (uint32_t)b.at(o) | ((uint32_t)b.at(o + 1) << 8) | ((uint32_t)b.at(o + 2) << 16) |
           ((uint32_t)b.at(o + 3) << 24);
}
inline float get_f32(const bytes &b, size_t o) { return u2f(get_u32(b, o)); }

/* Gray code of a binary value, from the definition g = b ^ (b >> 1). */
inline uint8_t ref_gray(uint8_t b) { return (uint8_t)(b ^ (b >> 1)); }

struct golden {
    std::string name;
    uint8_t type, seq;
    bytes payload, framed;
};

/* The firmware/ directory found from the test program's own path: PlatformIO builds it as
 * firmware/.pio/build/<env>/program (native only; "" when unknown). */
inline std::string firmware_dir_from_exe() {
    char buf[4096];
    ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
    if (n <= 0) return "";
    buf[n] = 0;
    std::string p = buf;
    size_t k = p.rfind("/.pio/");
    return k == std::string::npos ? "" : p.substr(0, k);
}

/* Finds a file of the firmware tree, given relative to firmware/: $ENV_VAR, then relative to this
 * header's directory (__FILE__ is test/test_core/test_util.h as the compiler was given it;
 * PlatformIO passes paths relative to firmware/, the directory it runs the program in, plain g++
 * the path as typed), then from the program's own location, then the usual working directories. */
inline std::string firmware_file(const char *env_var, const std::string &rel) {
    std::vector<std::string> c;
    if (const char *e = getenv(env_var)) c.push_back(e);
    std::string f = __FILE__;
    size_t s = f.find_last_of('/');
    if (s != std::string::npos) c.push_back(f.substr(0, s) + "/../../" + rel);
    std::string fw = firmware_dir_from_exe();
    if (!fw.empty()) c.push_back(fw + "/" + rel);
    c.push_back(rel);
    c.push_back("firmware/" + rel);
    c.push_back("../" + rel);
    for (const std::string &p : c) {
        FILE *fh = fopen(p.c_str(), "r");
        if (fh) {
            fclose(fh);
            return p;
        }
    }
    return "";
}

inline std::string golden_path() { return firmware_file("GOLDEN_FRAMES", "test/golden_frames.txt"); }

inline std::vector<golden> load_golden() {
    std::vector<golden> v;
    std::string p = golden_path();
    FILE *fh = p.empty() ? nullptr : fopen(p.c_str(), "r");
    if (!fh) return v;
    char line[1024];
    while (fgets(line, sizeof line, fh)) {
        if (line[0] == '#' || line[0] == '\n' || line[0] == '\r') continue;
        char name[128], t[8], s[8], pl[512], fr[512];
        if (sscanf(line, "%127s %7s %7s %511s %511s", name, t, s, pl, fr) != 5) continue;
        golden g;
        g.name = name;
        g.type = (uint8_t)strtoul(t, nullptr, 16);
        g.seq = (uint8_t)strtoul(s, nullptr, 16);
        g.payload = from_hex(pl);
        g.framed = from_hex(fr);
        v.push_back(g);
    }
    fclose(fh);
    return v;
}

} // namespace tu

#endif
