/* The bank_file reader of the UnfalsifiedSupervisor: the C twin of supervisor.load_bank
 * (Python's csv.reader with the default dialect, float() of each field, the same checks in
 * the same order and the same messages). */
#include <errno.h>
#include <locale.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "supervisor_internal.h"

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
 * digits, no hexadecimal; the decimal point read whatever the C locale. 0 if not a number. */
static int parse_float(const char *field, double *out)
{
    char buf[512];
    size_t n = 0;
    const char *s = field, *e;
    char point = '.';
    const struct lconv *lc = localeconv();
    if (lc && lc->decimal_point && lc->decimal_point[0])
        point = lc->decimal_point[0];
    s = strip(s, &e);
    if (e == s || (size_t)(e - s) >= sizeof buf)
        return 0;
    for (const char *p = s; p < e; p++) {
        char ch = *p;
        if (ch == 'x' || ch == 'X' || ch == '(' || ch == ',')
            return 0;
        if (ch == '_') {
            int digit_before = p > s && p[-1] >= '0' && p[-1] <= '9';
            int digit_after = p + 1 < e && p[1] >= '0' && p[1] <= '9';
            if (!digit_before || !digit_after)
                return 0;
            continue;
        }
        if (ch == '.')
            ch = point;
        else if (ch == point)
            return 0; /* a locale's own point is not Python's */
        buf[n++] = ch;
    }
    buf[n] = '\0';
    {
        char *end;
        errno = 0;
        double v = strtod(buf, &end);
        if (end != buf + n)
            return 0;
        *out = v; /* overflow gives +-inf, as Python's float() does */
    }
    return 1;
}

typedef struct {
    char **fields;
    size_t n;
} Row;

static void free_rows(Instance *c, Row *rows, size_t nrows)
{
    if (rows == NULL)
        return;
    for (size_t i = 0; i < nrows; i++)
        fmu_free(c, rows[i].fields);
    fmu_free(c, rows);
}

/* Split text (NUL-terminated, modified in place) into rows of fields as Python's csv.reader
 * does with the default dialect (',' delimiter, '"' quotes, "" an escaped quote, \r, \n or
 * \r\n ending a record outside quotes).  Rows that are empty or only whitespace are dropped,
 * as load_bank drops them.  NULL (with *nrows = 0) if out of memory. */
static Row *split_csv(Instance *c, char *text, size_t len, size_t *nrows, int *oom)
{
    size_t cap_rows = 64, n_rows = 0;
    Row *rows = fmu_calloc(c, cap_rows, sizeof(Row));
    size_t i = 0;
    *oom = 0;
    *nrows = 0;
    if (rows == NULL) {
        *oom = 1;
        return NULL;
    }
    while (i < len) {
        size_t cap_f = 8, nf = 0;
        char **fields = fmu_calloc(c, cap_f, sizeof(char *));
        int end_of_record = 0;
        if (fields == NULL)
            goto out_of_memory;
        while (!end_of_record) {
            /* one field, written compactly at its own start */
            char *start = text + i, *w = start;
            if (i < len && text[i] == '"') {
                i++;
                for (;;) {
                    if (i >= len)
                        break;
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
                end_of_record = 1;
            } else if (text[i] == ',') {
                i++;
            } else {
                if (text[i] == '\r' && i + 1 < len && text[i + 1] == '\n')
                    i++;
                i++;
                end_of_record = 1;
            }
            *w = '\0'; /* w never passes the delimiter it replaced */
            if (nf == cap_f) {
                char **more = fmu_calloc(c, 2 * cap_f, sizeof(char *));
                if (more == NULL) {
                    fmu_free(c, fields);
                    goto out_of_memory;
                }
                memcpy(more, fields, nf * sizeof(char *));
                fmu_free(c, fields);
                fields = more;
                cap_f *= 2;
            }
            fields[nf++] = start;
        }
        {
            /* a record with one empty field is an empty line; keep rows with a non-blank cell */
            int blank = 1;
            for (size_t k = 0; k < nf && blank; k++)
                for (const char *p = fields[k]; *p; p++)
                    if (!is_space(*p)) {
                        blank = 0;
                        break;
                    }
            if (blank) {
                fmu_free(c, fields);
                continue;
            }
        }
        if (n_rows == cap_rows) {
            Row *more = fmu_calloc(c, 2 * cap_rows, sizeof(Row));
            if (more == NULL) {
                fmu_free(c, fields);
                goto out_of_memory;
            }
            memcpy(more, rows, n_rows * sizeof(Row));
            fmu_free(c, rows);
            rows = more;
            cap_rows *= 2;
        }
        rows[n_rows].fields = fields;
        rows[n_rows].n = nf;
        n_rows++;
    }
    *nrows = n_rows;
    return rows;
out_of_memory:
    free_rows(c, rows, n_rows);
    *oom = 1;
    return NULL;
}

static int is_folder(const char *path)
{
#ifdef _WIN32
    struct _stat64 st;
    return _stat64(path, &st) == 0 && (st.st_mode & _S_IFMT) == _S_IFDIR;
#else
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
#endif
}

/* load_bank(path): the bank into m (m->f.n and the arrays).  0 on error (logged, naming
 * bank_file and, for a bad row, its line among the non-blank rows, as load_bank counts). */
int load_bank(Instance *c, Sup *m, const char *path)
{
    FILE *fp;
    long size;
    unsigned char *data = NULL;
    size_t len, off = 0, nrows = 0;
    Row *rows = NULL;
    int oom, ok = 0, cols[N_PAR];
    const char *shown = path;
    if (is_folder(path)) {
        fmu_log(c, fmi2Error, "bank_file %s: is a folder, not a CSV file", shown);
        return 0;
    }
    fp = fopen(path, "rb");
    if (fp == NULL) {
        fmu_log(c, fmi2Error, "bank_file %s: cannot read (%s)", shown, strerror(errno));
        return 0;
    }
    if (fseek(fp, 0, SEEK_END) != 0 || (size = ftell(fp)) < 0 || fseek(fp, 0, SEEK_SET) != 0) {
        fmu_log(c, fmi2Error, "bank_file %s: cannot read (%s)", shown, strerror(errno));
        fclose(fp);
        return 0;
    }
    if (size > MAX_BANK_BYTES) {
        fmu_log(c, fmi2Error, "bank_file %s: %ld bytes, more than the limit of %ld", shown, size,
                MAX_BANK_BYTES);
        fclose(fp);
        return 0;
    }
    data = fmu_calloc(c, (size_t)size + 1, 1);
    if (data == NULL) {
        fmu_log(c, fmi2Error, "bank_file %s: out of memory for %ld bytes", shown, size);
        fclose(fp);
        return 0;
    }
    len = fread(data, 1, (size_t)size, fp);
    if (ferror(fp)) {
        fmu_log(c, fmi2Error, "bank_file %s: cannot read (%s)", shown, strerror(errno));
        fclose(fp);
        goto done;
    }
    fclose(fp);
    data[len] = '\0';
    /* UTF-8, an optional byte-order mark */
    if (len >= 3 && data[0] == 0xef && data[1] == 0xbb && data[2] == 0xbf)
        off = 3;
    for (size_t i = off; i < len;) {
        size_t k = utf8_seq(data + i, len - i);
        if (k == 0) {
            fmu_log(c, fmi2Error, "bank_file %s: not UTF-8 text (byte %llu)", shown,
                    (unsigned long long)(i - off));
            goto done;
        }
        i += k;
    }
    for (size_t i = off; i < len; i++)
        if (data[i] == '\0') {
            fmu_log(c, fmi2Error, "bank_file %s: not a CSV file (a NUL byte at %llu)", shown,
                    (unsigned long long)(i - off));
            goto done;
        }
    rows = split_csv(c, (char *)data + off, len - off, &nrows, &oom);
    if (oom) {
        fmu_log(c, fmi2Error, "bank_file %s: out of memory", shown);
        goto done;
    }
    if (nrows > 0 && nrows - 1 > MAX_CANDIDATES) {
        fmu_log(c, fmi2Error,
                "bank_file %s: %llu candidate rows, more than the limit of %d "
                "(n_candidates)",
                shown, (unsigned long long)(nrows - 1), MAX_CANDIDATES);
        goto done;
    }
    if (nrows == 0) {
        fmu_log(c, fmi2Error, "bank_file %s: empty", shown);
        goto done;
    }
    {
        /* the header: the eight names in any order, each once */
        int good = rows[0].n == N_PAR;
        for (int p = 0; p < N_PAR; p++)
            cols[p] = -1;
        for (size_t k = 0; good && k < rows[0].n; k++) {
            /* strip the cell */
            const char *e;
            char *s = (char *)strip(rows[0].fields[k], &e);
            s[e - s] = '\0';
            rows[0].fields[k] = s;
            int found = 0;
            for (int p = 0; p < N_PAR; p++)
                if (strcmp(s, PARAMETER_ORDER[p]) == 0 && cols[p] < 0) {
                    cols[p] = (int)k;
                    found = 1;
                    break;
                }
            good = found;
        }
        if (!good) {
            char got[512] = "";
            size_t used = 0;
            for (size_t k = 0; k < rows[0].n && used + 2 < sizeof got; k++) {
                int w = snprintf(got + used, sizeof got - used, "%s%s", k ? "," : "",
                                 rows[0].fields[k]);
                if (w < 0)
                    break;
                used += (size_t)w;
            }
            fmu_log(c, fmi2Error,
                    "bank_file %s: header must be "
                    "M11,D11,M22,D22,M33,D33,M44,D44, got %s",
                    shown, got);
            goto done;
        }
    }
    if (nrows == 1) {
        fmu_log(c, fmi2Error, "bank_file %s: no candidate rows", shown);
        goto done;
    }
    /* check every row before allocating the bank */
    for (size_t r = 1; r < nrows; r++) {
        double v;
        if (rows[r].n != N_PAR) {
            fmu_log(c, fmi2Error, "bank_file %s, line %llu: expected %d values", shown,
                    (unsigned long long)(r + 1), N_PAR);
            goto done;
        }
        for (int p = 0; p < N_PAR; p++)
            if (!parse_float(rows[r].fields[cols[p]], &v)) {
                fmu_log(c, fmi2Error, "bank_file %s, line %llu: not a number", shown,
                        (unsigned long long)(r + 1));
                goto done;
            }
        for (int p = 0; p < N_PAR; p++) {
            char b[40];
            parse_float(rows[r].fields[cols[p]], &v);
            if (!(isfinite(v) && v > 0)) {
                fmu_log(c, fmi2Error, "bank_file %s, line %llu: %s = %s must be > 0", shown,
                        (unsigned long long)(r + 1), PARAMETER_ORDER[p], fmu_repr(b, v));
                goto done;
            }
        }
    }
    if (!alloc_arrays(c, m, nrows - 1))
        goto done;
    m->f.n = (int)(nrows - 1);
    for (size_t r = 1; r < nrows; r++)
        for (int p = 0; p < N_PAR; p++)
            parse_float(rows[r].fields[cols[p]], &m->bank[(r - 1) * N_PAR + p]);
    ok = 1;
done:
    free_rows(c, rows, nrows);
    fmu_free(c, data);
    return ok;
}
