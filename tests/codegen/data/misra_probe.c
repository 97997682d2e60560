/* A probe for tests/codegen/test_misra.py: one MISRA C 2012 violation the generated code does
 * not have (rule 15.1, goto), so a check that reports it cannot be a check that never fails. */
int probe(int x)
{
    if (x > 0) {
        goto done;
    }
    x = -x;
done:
    return x;
}
