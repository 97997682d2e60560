/* A probe for tests/codegen/test_targets.py: everything the embedded profile forbids, once.
 * Compiled for the Cortex-M4F with its single-precision FPU, it needs malloc, free and printf
 * (heap, stdio), and a double soft-float routine (__aeabi_d*) and sin for its double arithmetic. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

float probe(float x, int n)
{
    double *buffer = malloc(sizeof(double) * (size_t)n);
    double y = (double)x * 1.5 + sin((double)x);
    if (buffer != NULL) {
        buffer[0] = y;
        printf("%f\n", buffer[0]);
        free(buffer);
    }
    return (float)y;
}
