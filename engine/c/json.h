/* Minimal JSON reader for pack.json (C99): objects, arrays, strings (no \u escapes beyond
 * ASCII), numbers, true/false/null. Not a general-purpose parser. */
#ifndef DEEPAO_JSON_H
#define DEEPAO_JSON_H
#include <stddef.h>

typedef enum { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ } jtype;

typedef struct jval {
    jtype type;
    double num;
    char *str;              /* J_STR; also the key when inside an object */
    char *key;
    struct jval *child;     /* first element / member */
    struct jval *next;      /* next sibling */
} jval;

jval *json_parse(const char *text, char *err, size_t errlen);
void json_free(jval *v);
jval *json_get(const jval *obj, const char *key);   /* member by key, or NULL */
jval *json_at(const jval *arr, int i);              /* element i, or NULL */
int json_len(const jval *arr);
#endif
