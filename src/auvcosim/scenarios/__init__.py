"""The scenario catalogue: sea states, sensors, payload changes and controllers, and the closed
loop's variants built from them (:mod:`~auvcosim.scenarios.catalogue`).

The file format they are written in (SSD, SSV, ``.ssp``) is :mod:`auvcosim.ssp`'s business; this
package only says what each scenario is.
"""

from .catalogue import (
    CURRENT,
    DEFAULT_FILE,
    NOISE,
    NOMINAL_VARIANT,
    PARAMETER_SETS,
    PAYLOAD,
    SATURATION,
    SCENARIOS,
    VARIANTS,
    WAVES,
    ParameterSet,
    Variant,
    available,
    variant_file,
)

__all__ = ["DEFAULT_FILE", "NOMINAL_VARIANT", "ParameterSet", "PARAMETER_SETS", "Variant",
           "VARIANTS", "SCENARIOS", "available", "variant_file", "SATURATION", "CURRENT",
           "WAVES", "NOISE", "PAYLOAD"]
