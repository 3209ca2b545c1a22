/* json.h: the few JSON writers sdray's --stats objects share. Write to a stdio stream; no
 * allocation, no error reporting (the caller checks ferror or fclose of its stream).
 */
#ifndef SDR_JSON_H
#define SDR_JSON_H

#include <stdio.h>

#ifdef __cplusplus
extern "C" {
#endif

/* s as a JSON string literal (quotes, backslashes and control characters escaped). O(len). */
void sdr_json_string(FILE *f, const char *s);

/* v with 9 significant digits, or null for NaN and infinities (JSON has neither). */
void sdr_json_number(FILE *f, double v);

/* One member `  "name": {"min": lo, "max": hi, "mean": mean}` and ",\n" (or "\n" when last). */
void sdr_json_range(FILE *f, const char *name, double lo, double hi, double mean, int last);

#ifdef __cplusplus
}
#endif

#endif
