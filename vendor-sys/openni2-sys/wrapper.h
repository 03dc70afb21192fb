/* The C API of OpenNI2 (Debian libopenni2-dev). Parsed as C++ by build.rs: OniCTypes.h refers
 * to `_OniDevice` without the `struct` keyword, which is not valid C. */
#include <OniCAPI.h>

/* ONI_API_VERSION is built by a function-like macro that bindgen does not evaluate; a constant
 * it can evaluate. (oniInitialize ignores its argument in 2.2.0.33, but pass the right one.) */
static const int ONI_API_VERSION_VALUE = ONI_API_VERSION;
