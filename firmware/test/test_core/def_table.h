/* def_table.h - the test's own reading of firmware/src/param_table.def (parsed at run time
 * with sscanf, independent of params.cpp), to check the firmware's table against. */
#ifndef DEF_TABLE_H
#define DEF_TABLE_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <string>
#include <vector>

#include "test_util.h"

namespace tu {

struct def_row {
    int id;
    std::string name, type;
    float def, min, max;
    bool live;
    bool new_off; /* PF_NEW_OFF: missing from a migrated image -> its maximum */
};

inline std::string def_path() { return firmware_file("PARAM_TABLE_DEF", "src/param_table.def"); }

inline std::string trim(const std::string &s) {
    size_t a = s.find_first_not_of(" \t"), b = s.find_last_not_of(" \t");
    return a == std::string::npos ? "" : s.substr(a, b - a + 1);
}

inline std::vector<def_row> load_def() {
    std::vector<def_row> rows;
    std::string p = def_path();
    FILE *fh = p.empty() ? nullptr : fopen(p.c_str(), "r");
    if (!fh) return rows;
    char line[1024];
    while (fgets(line, sizeof line, fh)) {
        std::string l = line;
        if (l.compare(0, 6, "PARAM(") != 0) continue;
        std::vector<std::string> f;
        size_t i = 6;
        std::string cur;
        bool q = false;
        for (; i < l.size(); i++) {
            char ch = l[i];
            if (ch == '"') q = !q;
            if (ch == ',' && !q) {
                f.push_back(trim(cur));
                cur.clear();
            } else {
                cur += ch;
            }
        }
        f.push_back(trim(cur));
        if (f.size() < 9) continue;
        def_row r;
        r.id = atoi(f[0].c_str());
        r.name = f[1];
        r.type = f[2];
        r.def = strtof(f[3].c_str(), nullptr); /* strtof stops at the 'f' suffix */
        r.min = strtof(f[4].c_str(), nullptr);
        r.max = strtof(f[5].c_str(), nullptr);
        r.live = f[7].find("LIVE") != std::string::npos;
        r.new_off = f[7].find("NEW_OFF") != std::string::npos;
        rows.push_back(r);
    }
    fclose(fh);
    return rows;
}

/* default as the 4 wire bytes: float bits for F32, the integer for U8/U16 */
inline uint32_t def_raw(const def_row &r) {
    if (r.type == "F32") {
        uint32_t u;
        memcpy(&u, &r.def, 4);
        return u;
    }
    return (uint32_t)r.def;
}

/* the table hash rule of params.h over any rows (e.g. an older firmware's table), bitwise CRC written here */
inline uint16_t rows_hash(const std::vector<def_row> &rows) {
    std::vector<uint8_t> b;
    for (const auto &r : rows) {
        b.push_back((uint8_t)r.id);
        b.push_back(r.type == "U8" ? 0 : r.type == "U16" ? 1 : 2);
        b.insert(b.end(), r.name.begin(), r.name.end());
        b.push_back(0);
        float v[3] = {r.def, r.min, r.max};
        for (float f : v) {
            uint32_t u;
            memcpy(&u, &f, 4);
            for (int i = 0; i < 4; i++) b.push_back((uint8_t)(u >> (8 * i)));
        }
    }
    uint16_t crc = 0xFFFF;
    for (uint8_t x : b) {
        crc ^= (uint16_t)(x << 8);
        for (int k = 0; k < 8; k++) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

/* the table hash of param_table.def as parsed here */
inline uint16_t def_hash() { return rows_hash(load_def()); }

inline uint8_t type_code(const def_row &r) { return r.type == "U8" ? 0 : r.type == "U16" ? 1 : 2; }

} // namespace tu

#endif
