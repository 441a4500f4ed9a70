/* bx_ref_f64.h — float64 references of the benchmarked laws (bx_ref_f64.c), host only. */
#ifndef TAU_BX_REF_F64_H
#define TAU_BX_REF_F64_H

#include <stdint.h>

typedef struct {
    const char *kind;
    int (*init)(const int32_t *params); /* same params as the fixed-point case */
    void (*step)(const double *in, double *out);
} bx_ref_t;

/* The reference of a case kind (its state reset), or NULL if there is none. */
const bx_ref_t *bx_ref_find(const char *kind);

#endif /* TAU_BX_REF_F64_H */
