/* fmu_core.c: the helpers of the version-neutral core (fmu_core.h) that every model uses. */
#include "fmu_core.h"

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *fmu_category(FmuStatus status) {
    switch (status) {
    case FMU_OK: return "logAll";
    case FMU_WARNING: return "logStatusWarning";
    case FMU_DISCARD: return "logStatusDiscard";
    case FMU_ERROR: return "logStatusError";
    default: return "logStatusFatal";
    }
}

void fmu_emit(const FmuHost *host, FmuStatus status, const char *category, const char *message) {
    if (host && host->log) host->log(host, status, category, message);
}

void fmu_vlogf(const FmuHost *host, FmuStatus status, const char *format, va_list args) {
    char message[4096];
    vsnprintf(message, sizeof message, format, args);
    fmu_emit(host, status, fmu_category(status), message);
}

void fmu_logf(const FmuHost *host, FmuStatus status, const char *format, ...) {
    va_list args;
    va_start(args, format);
    fmu_vlogf(host, status, format, args);
    va_end(args);
}

FmuStatus fmu_unsupported(const FmuHost *host, const char *function) {
    fmu_logf(host, FMU_ERROR, "%s is not supported by this FMU", function);
    return FMU_ERROR;
}

char *fmu_copy_text(const char *s) {
    size_t n = strlen(s ? s : "") + 1;
    char *out = malloc(n);
    if (out) memcpy(out, s ? s : "", n);
    return out;
}

int fmu_host_copy(FmuHost *to, const FmuHost *from) {
    *to = *from;
    to->instance_name = fmu_copy_text(from->instance_name);
    return to->instance_name != NULL;
}

void fmu_host_free(FmuHost *host) {
    free(host->instance_name);
    host->instance_name = NULL;
}

char *fmu_path_of_uri(const char *uri) {
    if (!uri) return NULL;
    const char *p = uri;
    int is_uri = 1;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    } else {
        is_uri = 0; /* FMI 3.0 passes a native path, where '%' is just a character */
    }
    char *out = malloc(strlen(p) + 1), *o = out;
    if (!out) return NULL;
    for (; *p; p++) {
        if (is_uri && p[0] == '%' && isxdigit((unsigned char)p[1]) && isxdigit((unsigned char)p[2])) {
            char hex[3] = {p[1], p[2], 0};
            *o++ = (char)strtol(hex, NULL, 16);
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    *o = '\0';
    while (o > out + 1 && o[-1] == '/') *--o = '\0';
    return out;
}
