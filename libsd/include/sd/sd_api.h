/* sd_api.h: how libsd marks its public symbols, and the guard against a mismatched SD_DIM.
 *
 * libsd is built with -fvisibility=hidden: only declarations marked SD_API are exported from
 * libsd.so, so its internals (the sd__ functions) are not part of its ABI and cannot clash with
 * a program's symbols.
 *
 * The library and a program must agree on SD_DIM (the sizes of sd_simplex_t, of the point arrays
 * and of the result structs depend on it). Every translation unit that includes a libsd header
 * refers to the symbol sd_abi_dim_<SD_DIM>, which only a library built for that dimension
 * defines: a program built with -DSD_DIM=3 against the 4D library fails to link with
 * "undefined reference to `sd_abi_dim_3'" instead of running with wrong struct sizes. (With GCC
 * and Clang; other compilers get no guard, and sd_dim() tells the library's dimension. A
 * translation unit that includes the headers only for their types and constants, in a program
 * that does not link libsd, may define SD_NO_DIM_GUARD before including them.)
 */
#ifndef SD_API_H
#define SD_API_H

#ifndef SD_DIM
#define SD_DIM 4
#endif
#if SD_DIM < 2 || SD_DIM > 4
#error "SD_DIM must be 2, 3 or 4 (vertex keys pack 16 bits per axis into 64 bits)"
#endif

#if defined(__GNUC__) && __GNUC__ >= 4
#define SD_API __attribute__((visibility("default")))
#else
#define SD_API
#endif

#define SD__ABI_TAG2(d) sd_abi_dim_##d
#define SD__ABI_TAG(d) SD__ABI_TAG2(d)

#ifdef __cplusplus
extern "C" {
#endif

/** SD_DIM of the library, under a name that carries it (sd_abi_dim_4 in the 4D library). Only
 *  the dimension guard below refers to it; programs ask sd_dim(). */
SD_API extern const int SD__ABI_TAG(SD_DIM);

#ifdef __cplusplus
}
#endif

#if defined(__GNUC__) && !defined(SD_NO_DIM_GUARD)
/* "used": emitted (and the reference kept) even though nothing reads it. */
static const int *const sd__dim_guard __attribute__((used, unused)) = &SD__ABI_TAG(SD_DIM);
#endif

#endif
