/* Minimal JSON reader for pack.json; see json.h. */
#include "json.h"

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct { const char *s; char *err; size_t errlen; int failed; } parser;

static void fail(parser *p, const char *msg) {
    if (!p->failed) snprintf(p->err, p->errlen, "%s near '%.20s'", msg, p->s);
    p->failed = 1;
}

static void ws(parser *p) { while (*p->s && isspace((unsigned char)*p->s)) p->s++; }

static jval *new_val(jtype t) {
    jval *v = calloc(1, sizeof(jval));
    if (v) v->type = t;
    return v;
}

static char *parse_string(parser *p) {
    if (*p->s != '"') { fail(p, "expected a string"); return NULL; }
    p->s++;
    size_t cap = 64, n = 0;
    char *out = malloc(cap);
    while (out && *p->s && *p->s != '"') {
        char c = *p->s++;
        if (c == '\\') {
            char e = *p->s++;
            switch (e) {
                case 'n': c = '\n'; break;
                case 't': c = '\t'; break;
                case 'r': c = '\r'; break;
                case 'b': c = '\b'; break;
                case 'f': c = '\f'; break;
                case 'u': { /* keep ASCII, replace the rest */
                    unsigned code = 0;
                    for (int i = 0; i < 4 && *p->s; i++, p->s++)
                        code = code * 16 + (isdigit((unsigned char)*p->s) ? *p->s - '0'
                                            : (tolower((unsigned char)*p->s) - 'a' + 10));
                    c = code < 128 ? (char)code : '?';
                    break;
                }
                case 0: fail(p, "unterminated escape"); free(out); return NULL;
                default: c = e;
            }
        }
        if (n + 2 > cap) { cap *= 2; out = realloc(out, cap); if (!out) break; }
        out[n++] = c;
    }
    if (!out) { fail(p, "out of memory"); return NULL; }
    if (*p->s != '"') { fail(p, "unterminated string"); free(out); return NULL; }
    p->s++;
    out[n] = 0;
    return out;
}

static jval *parse_value(parser *p, int depth);

static jval *parse_container(parser *p, int depth, int is_obj) {
    jval *v = new_val(is_obj ? J_OBJ : J_ARR), *last = NULL;
    p->s++;
    ws(p);
    if (*p->s == (is_obj ? '}' : ']')) { p->s++; return v; }
    for (;;) {
        char *key = NULL;
        ws(p);
        if (is_obj) {
            key = parse_string(p);
            ws(p);
            if (p->failed || *p->s != ':') { fail(p, "expected ':'"); free(key); break; }
            p->s++;
        }
        jval *c = parse_value(p, depth + 1);
        if (!c) { free(key); break; }
        c->key = key;
        if (last) last->next = c; else v->child = c;
        last = c;
        ws(p);
        if (*p->s == ',') { p->s++; continue; }
        if (*p->s == (is_obj ? '}' : ']')) { p->s++; return v; }
        fail(p, is_obj ? "expected ',' or '}'" : "expected ',' or ']'");
        break;
    }
    json_free(v);
    return NULL;
}

static jval *parse_value(parser *p, int depth) {
    if (depth > 64) { fail(p, "nested too deeply"); return NULL; }
    ws(p);
    if (*p->s == '{') return parse_container(p, depth, 1);
    if (*p->s == '[') return parse_container(p, depth, 0);
    if (*p->s == '"') {
        jval *v = new_val(J_STR);
        v->str = parse_string(p);
        if (!v->str) { free(v); return NULL; }
        return v;
    }
    if (!strncmp(p->s, "true", 4)) { p->s += 4; jval *v = new_val(J_BOOL); v->num = 1; return v; }
    if (!strncmp(p->s, "false", 5)) { p->s += 5; return new_val(J_BOOL); }
    if (!strncmp(p->s, "null", 4)) { p->s += 4; return new_val(J_NULL); }
    char *end;
    double d = strtod(p->s, &end);
    if (end == p->s) { fail(p, "unexpected character"); return NULL; }
    p->s = end;
    jval *v = new_val(J_NUM);
    v->num = d;
    return v;
}

jval *json_parse(const char *text, char *err, size_t errlen) {
    parser p = {text, err, errlen, 0};
    jval *v = parse_value(&p, 0);
    if (v) {
        ws(&p);
        if (*p.s) { fail(&p, "trailing characters"); json_free(v); v = NULL; }
    }
    return v;
}

void json_free(jval *v) {
    while (v) {
        jval *n = v->next;
        json_free(v->child);
        free(v->str);
        free(v->key);
        free(v);
        v = n;
    }
}

jval *json_get(const jval *obj, const char *key) {
    if (!obj || obj->type != J_OBJ) return NULL;
    for (jval *c = obj->child; c; c = c->next)
        if (c->key && !strcmp(c->key, key)) return c;
    return NULL;
}

jval *json_at(const jval *arr, int i) {
    if (!arr || (arr->type != J_ARR && arr->type != J_OBJ)) return NULL;
    jval *c = arr->child;
    while (c && i-- > 0) c = c->next;
    return c;
}

int json_len(const jval *arr) {
    int n = 0;
    if (!arr) return 0;
    for (jval *c = arr->child; c; c = c->next) n++;
    return n;
}
