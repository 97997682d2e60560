"""The verifier: generated code against the symbolic reference, scenarios and their claims."""

# the claim types and the [claims] parser register with the scenario format on import, so
# every scenario the verifier loads has its claim parts validated through their schemas
import modelgen.verify.claims  # noqa: F401
