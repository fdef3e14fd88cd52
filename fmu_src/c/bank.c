/* The bank_file reader of the UnfalsifiedSupervisor: the C twin of supervisor.load_bank
 * (Python's csv.reader with the default dialect, float() of each field, the same checks in
 * the same order and the same messages).
 *
 * The file is opened once, non-blocking (a FIFO without a writer never blocks), and refused
 * unless the open descriptor is a regular file (fstat: no device, FIFO, socket or folder); it
 * is read with the byte cap MAX_BANK_BYTES whatever its size claims, and its rows are checked
 * as they are parsed, so a file of too many rows is refused at the first row over the limit:
 * memory stays within the file's bytes plus the bank's values.  No call here depends on the
 * locale or keeps static state (no strerror, no localeconv).
 */
#ifndef _WIN32
#define _POSIX_C_SOURCE 200809L
#endif
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#ifdef _WIN32
#include <io.h>
#else
#include <unistd.h>
#endif

#include "supervisor_internal.h"

/* the fields of one record kept (a record may have more: they are counted) */
#define MAX_FIELDS 256

/* The number of bytes of a valid UTF-8 sequence at s (at most len), or 0 if invalid. */
static size_t utf8_seq(const unsigned char *s, size_t len)
{
    unsigned char b = s[0];
    size_t k;
    uint32_t cp;
    if (b < 0x80)
        return 1;
    if (b >= 0xc2 && b <= 0xdf)
        k = 2, cp = b & 0x1f;
    else if (b >= 0xe0 && b <= 0xef)
        k = 3, cp = b & 0x0f;
    else if (b >= 0xf0 && b <= 0xf4)
        k = 4, cp = b & 0x07;
    else
        return 0;
    if (len < k)
        return 0;
    for (size_t i = 1; i < k; i++) {
        if ((s[i] & 0xc0) != 0x80)
            return 0;
        cp = (cp << 6) | (s[i] & 0x3f);
    }
    if ((k == 3 && (cp < 0x800 || (cp >= 0xd800 && cp <= 0xdfff)))
        || (k == 4 && (cp < 0x10000 || cp > 0x10ffff)))
        return 0;
    return k;
}

/* Python's str.strip() whitespace (ASCII) */
static int is_space(char ch)
{
    return ch == ' ' || ch == '\t' || ch == '\n' || ch == '\r' || ch == '\f' || ch == '\v';
}

/* s stripped: its first non-space character, *end cut after its last one (not written) */
static const char *strip(const char *s, const char **end)
{
    const char *e;
    while (is_space(*s))
        s++;
    e = s + strlen(s);
    while (e > s && is_space(e[-1]))
        e--;
    *end = e;
    return s;
}

/* Python's float() of one CSV field: surrounding whitespace allowed, underscores only between
 * digits, no hexadecimal, ASCII only.  strtod reads the locale's decimal point, so the field's
 * '.' is rewritten into the point that snprintf writes in the current locale (a thread-safe
 * probe): the result is the same under any LC_NUMERIC.  0 if not a number. */
static int parse_float(const char *field, double *out)
{
    char buf[512], probe[16], *end;
    size_t n = 0, np;
    const char *s = field, *e, *point;
    snprintf(probe, sizeof probe, "%.1f", 0.5); /* "0" point "5" */
    point = probe + 1;
    np = strlen(point) - 1;
    s = strip(s, &e);
    if (e == s || (size_t)(e - s) * (np > 1 ? np : 1) >= sizeof buf)
        return 0;
    for (const char *p = s; p < e; p++) {
        char ch = *p;
        if (ch == 'x' || ch == 'X' || ch == '(' || ch == ',' || (unsigned char)ch >= 0x80)
            return 0;
        if (ch == '_') {
            int digit_before = p > s && p[-1] >= '0' && p[-1] <= '9';
            int digit_after = p + 1 < e && p[1] >= '0' && p[1] <= '9';
            if (!digit_before || !digit_after)
                return 0;
            continue;
        }
        if (ch == '.') {
            memcpy(buf + n, point, np);
            n += np;
        } else {
            buf[n++] = ch;
        }
    }
    buf[n] = '\0';
    *out = strtod(buf, &end); /* overflow gives +-inf, as Python's float() does */
    return end == buf + n;
}

/* The words of an errno value (glibc's, which Python's OSError.strerror shows), without
 * strerror (not thread-safe). */
static const char *errno_text(int e, char buf[32])
{
    switch (e) {
    case ENOENT:
        return "No such file or directory";
    case EACCES:
        return "Permission denied";
    case EISDIR:
        return "Is a directory";
    case ENOTDIR:
        return "Not a directory";
    case ENAMETOOLONG:
        return "File name too long";
    case EMFILE:
        return "Too many open files";
    case ENFILE:
        return "Too many open files in system";
    case EIO:
        return "Input/output error";
    case ENOMEM:
        return "Cannot allocate memory";
    case EINVAL:
        return "Invalid argument";
#ifdef ELOOP
    case ELOOP:
        return "Too many levels of symbolic links";
#endif
    default:
        snprintf(buf, 32, "error %d", e);
        return buf;
    }
}

static void cannot_read(Instance *c, const char *path, int e)
{
    char buf[32];
    fmu_log(c, fmi2Error, "bank_file %s: cannot read (%s)", path, errno_text(e, buf));
}

#ifdef _WIN32
typedef struct _stat64 FileStat;
#define open_file(path) _open(path, _O_RDONLY | _O_BINARY)
#define stat_file(fd, st) _fstat64(fd, st)
#define read_file(fd, p, n) _read(fd, p, (unsigned)(n))
#define close_file(fd) _close(fd)
#define IS_FOLDER(m) (((m) & _S_IFMT) == _S_IFDIR)
#define IS_REGULAR(m) (((m) & _S_IFMT) == _S_IFREG)
#else
typedef struct stat FileStat;
#define open_file(path) open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC)
#define stat_file(fd, st) fstat(fd, st)
#define read_file(fd, p, n) read(fd, p, n)
#define close_file(fd) close(fd)
#define IS_FOLDER(m) S_ISDIR(m)
#define IS_REGULAR(m) S_ISREG(m)
#endif

/* Read up to MAX_BANK_BYTES + 1 bytes of fd into a buffer of *cap bytes (grown as needed, one
 * byte kept for a NUL); *len the bytes read.  0 on a read error or out of memory (errno set). */
static int read_capped(Instance *c, int fd, unsigned char **data, size_t *cap, size_t *len)
{
    for (;;) {
        long got;
        if (*len + 1 >= *cap) {
            size_t more = *cap * 2 > MAX_BANK_BYTES + 2 ? MAX_BANK_BYTES + 2 : *cap * 2;
            unsigned char *grown;
            if (*len > MAX_BANK_BYTES)
                return 1;
            grown = fmu_calloc(c, more, 1);
            if (grown == NULL) {
                errno = ENOMEM;
                return 0;
            }
            memcpy(grown, *data, *len);
            fmu_free(c, *data);
            *data = grown;
            *cap = more;
        }
        got = (long)read_file(fd, *data + *len, *cap - 1 - *len);
        if (got < 0 && errno == EINTR)
            continue;
        if (got < 0)
            return 0;
        if (got == 0)
            return 1;
        *len += (size_t)got;
    }
}

/* The regular file path, opened once, its bytes into *data (NUL-terminated, *len of them). */
static int read_bank_file(Instance *c, const char *path, unsigned char **data, size_t *len)
{
    FileStat st;
    size_t cap;
    int fd = open_file(path), ok = 0;
    *data = NULL;
    *len = 0;
    if (fd < 0) {
        cannot_read(c, path, errno);
        return 0;
    }
    if (stat_file(fd, &st) != 0) {
        cannot_read(c, path, errno);
    } else if (IS_FOLDER(st.st_mode)) {
        fmu_log(c, fmi2Error, "bank_file %s: is a folder, not a CSV file", path);
    } else if (!IS_REGULAR(st.st_mode)) {
        fmu_log(c, fmi2Error, "bank_file %s: not a regular file (a device, FIFO or socket)", path);
    } else if ((long long)st.st_size > MAX_BANK_BYTES) {
        fmu_log(c, fmi2Error, "bank_file %s: %lld bytes, more than the limit of %ld", path,
                (long long)st.st_size, MAX_BANK_BYTES);
    } else {
        cap = (size_t)st.st_size + 2; /* a file grown since: read on, up to the cap */
        *data = fmu_calloc(c, cap, 1);
        if (*data == NULL)
            fmu_log(c, fmi2Error, "bank_file %s: out of memory for %lld bytes", path,
                    (long long)st.st_size);
        else if (!read_capped(c, fd, data, &cap, len))
            cannot_read(c, path, errno);
        else if (*len > MAX_BANK_BYTES)
            fmu_log(c, fmi2Error, "bank_file %s: %llu bytes, more than the limit of %ld", path,
                    (unsigned long long)*len, MAX_BANK_BYTES);
        else
            ok = 1;
    }
    close_file(fd);
    if (!ok) {
        fmu_free(c, *data);
        *data = NULL;
        return 0;
    }
    (*data)[*len] = '\0';
    return 1;
}

/* UTF-8 text (after a byte-order mark: *off) without a NUL byte, as load_bank decodes it */
static int check_text(Instance *c, const char *path, const unsigned char *data, size_t len,
                      size_t *off)
{
    *off = len >= 3 && data[0] == 0xef && data[1] == 0xbb && data[2] == 0xbf ? 3 : 0;
    for (size_t i = *off; i < len;) {
        size_t k = utf8_seq(data + i, len - i);
        if (k == 0) {
            fmu_log(c, fmi2Error, "bank_file %s: not UTF-8 text (byte %llu)", path,
                    (unsigned long long)(i - *off));
            return 0;
        }
        i += k;
    }
    for (size_t i = *off; i < len; i++)
        if (data[i] == '\0') {
            fmu_log(c, fmi2Error, "bank_file %s: not a CSV file (a NUL byte at %llu)", path,
                    (unsigned long long)(i - *off));
            return 0;
        }
    return 1;
}

/* Python's csv.reader over text (default dialect: ',' delimiter, '"' quotes, "" an escaped
 * quote, \r, \n or \r\n ending a record outside quotes), one record at a time, each field
 * written compactly in place at its own start and NUL-terminated. */
typedef struct {
    char *text;
    size_t len, i;
    char *fields[MAX_FIELDS];
    size_t nf; /* the record's fields (the first MAX_FIELDS kept) */
} Reader;

/* One field from r->i; *end_of_record set at a record's end.  Returns the field's start. */
static char *next_field(Reader *r, int *end_of_record)
{
    char *text = r->text, *start = text + r->i, *w = start;
    size_t i = r->i, len = r->len;
    if (i < len && text[i] == '"') {
        i++;
        while (i < len) {
            if (text[i] == '"') {
                if (i + 1 < len && text[i + 1] == '"') {
                    *w++ = '"';
                    i += 2;
                    continue;
                }
                i++;
                break;
            }
            *w++ = text[i++];
        }
    }
    /* unquoted part (or what follows a closing quote) */
    while (i < len && text[i] != ',' && text[i] != '\n' && text[i] != '\r')
        *w++ = text[i++];
    if (i >= len) {
        *end_of_record = 1;
    } else if (text[i] == ',') {
        i++;
    } else {
        if (text[i] == '\r' && i + 1 < len && text[i + 1] == '\n')
            i++;
        i++;
        *end_of_record = 1;
    }
    *w = '\0'; /* w never passes the delimiter it replaced */
    r->i = i;
    return start;
}

static int is_blank(const char *s)
{
    for (; *s; s++)
        if (!is_space(*s))
            return 0;
    return 1;
}

/* The next record that has a non-blank cell (records that are empty or only whitespace are
 * dropped, as load_bank drops them); 0 at the end of the text. */
static int next_record(Reader *r)
{
    while (r->i < r->len) {
        int end_of_record = 0, blank = 1;
        r->nf = 0;
        while (!end_of_record) {
            char *field = next_field(r, &end_of_record);
            blank = blank && is_blank(field);
            if (r->nf < MAX_FIELDS)
                r->fields[r->nf] = field;
            r->nf++;
        }
        if (!blank)
            return 1;
    }
    return 0;
}

/* The header: the eight names in any order, each once; cols[p] the field of PARAMETER_ORDER[p]. */
static int header_columns(Instance *c, const char *path, Reader *r, int cols[N_PAR])
{
    int good = r->nf == N_PAR;
    char got[512] = "";
    size_t used = 0;
    for (int p = 0; p < N_PAR; p++)
        cols[p] = -1;
    for (size_t k = 0; k < r->nf && k < MAX_FIELDS; k++) {
        const char *e;
        char *s = (char *)strip(r->fields[k], &e);
        s[e - s] = '\0';
        r->fields[k] = s;
    }
    for (size_t k = 0; good && k < r->nf; k++) {
        int found = 0;
        for (int p = 0; p < N_PAR && !found; p++)
            if (strcmp(r->fields[k], PARAMETER_ORDER[p]) == 0 && cols[p] < 0) {
                cols[p] = (int)k;
                found = 1;
            }
        good = found;
    }
    if (good)
        return 1;
    for (size_t k = 0; k < r->nf && k < MAX_FIELDS && used + 2 < sizeof got; k++) {
        int w = snprintf(got + used, sizeof got - used, "%s%s", k ? "," : "", r->fields[k]);
        if (w < 0)
            break;
        used += (size_t)w;
    }
    fmu_log(c, fmi2Error, "bank_file %s: header must be M11,D11,M22,D22,M33,D33,M44,D44, got %s",
            path, got);
    return 0;
}

/* One candidate row (line: its number among the non-blank rows) into v (PARAMETER_ORDER). */
static int candidate_row(Instance *c, const char *path, const Reader *r, const int cols[N_PAR],
                         size_t line, double v[N_PAR])
{
    char b[40];
    if (r->nf != N_PAR) {
        fmu_log(c, fmi2Error, "bank_file %s, line %llu: expected %d values", path,
                (unsigned long long)line, N_PAR);
        return 0;
    }
    for (int p = 0; p < N_PAR; p++)
        if (!parse_float(r->fields[cols[p]], &v[p])) {
            fmu_log(c, fmi2Error, "bank_file %s, line %llu: not a number", path,
                    (unsigned long long)line);
            return 0;
        }
    for (int p = 0; p < N_PAR; p++)
        if (!(isfinite(v[p]) && v[p] > 0)) {
            fmu_log(c, fmi2Error, "bank_file %s, line %llu: %s = %s must be > 0", path,
                    (unsigned long long)line, PARAMETER_ORDER[p], fmu_repr(b, v[p]));
            return 0;
        }
    return 1;
}

/* Append one row of values to the growing *rows (*n rows, room for *cap). */
static int append_row(Instance *c, double **rows, size_t *n, size_t *cap, const double v[N_PAR])
{
    if (*n == *cap) {
        size_t more = *cap ? 2 * *cap : 64;
        double *grown = fmu_calloc(c, more * N_PAR, sizeof(double));
        if (grown == NULL)
            return 0;
        if (*n)
            memcpy(grown, *rows, *n * N_PAR * sizeof(double));
        fmu_free(c, *rows);
        *rows = grown;
        *cap = more;
    }
    memcpy(*rows + *n * N_PAR, v, N_PAR * sizeof(double));
    (*n)++;
    return 1;
}

/* The rows of the text after the header, checked as they are parsed, into m's bank. */
static int parse_bank(Instance *c, Sup *m, const char *path, Reader *r)
{
    int cols[N_PAR], ok = 0;
    double *rows = NULL, v[N_PAR];
    size_t n = 0, cap = 0;
    if (!next_record(r)) {
        fmu_log(c, fmi2Error, "bank_file %s: empty", path);
        return 0;
    }
    if (!header_columns(c, path, r, cols))
        return 0;
    while (next_record(r)) {
        if (n == MAX_CANDIDATES) {
            fmu_log(c, fmi2Error,
                    "bank_file %s: more than %d candidate rows (the limit of n_candidates)", path,
                    MAX_CANDIDATES);
            goto done;
        }
        if (!candidate_row(c, path, r, cols, n + 2, v))
            goto done;
        if (!append_row(c, &rows, &n, &cap, v)) {
            fmu_log(c, fmi2Error, "bank_file %s: out of memory", path);
            goto done;
        }
    }
    if (n == 0) {
        fmu_log(c, fmi2Error, "bank_file %s: no candidate rows", path);
        goto done;
    }
    if (!alloc_arrays(c, m, n))
        goto done;
    m->f.n = (int)n;
    memcpy(m->bank, rows, n * N_PAR * sizeof(double));
    ok = 1;
done:
    fmu_free(c, rows);
    return ok;
}

int load_bank(Instance *c, Sup *m, const char *path)
{
    unsigned char *data;
    size_t len, off;
    int ok = 0;
    if (!read_bank_file(c, path, &data, &len))
        return 0;
    if (check_text(c, path, data, len, &off)) {
        Reader r;
        r.text = (char *)data + off;
        r.len = len - off;
        r.i = 0;
        r.nf = 0;
        ok = parse_bank(c, m, path, &r);
    }
    fmu_free(c, data);
    return ok;
}
