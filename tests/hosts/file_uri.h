/* The test hosts' resource-location URI: "file://" + the path with every byte outside
 * [A-Za-z0-9/._~-] written %XX. */
#ifndef AUV_COSIM_TEST_FILE_URI_H
#define AUV_COSIM_TEST_FILE_URI_H

#include <stdio.h>
#include <string.h>

static void file_uri(const char *path, char *out, size_t size) {
    size_t n = (size_t)snprintf(out, size, "file://");
    for (const unsigned char *p = (const unsigned char *)path; *p && n + 4 < size; p++) {
        if ((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9') || strchr("/._~-", *p))
            out[n++] = (char)*p;
        else
            n += (size_t)snprintf(out + n, size - n, "%%%02X", *p);
    }
    out[n] = '\0';
}

#endif
