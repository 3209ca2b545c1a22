/* json.c: JSON writers for --stats (see json.h). */
#include "json.h"

#include <math.h>

void
sdr_json_string(FILE *f, const char *s)
{
  fputc('"', f);
  for (; *s; s++) {
    unsigned char ch = (unsigned char)*s;
    if (ch == '"' || ch == '\\')
      fprintf(f, "\\%c", ch);
    else if (ch < 0x20)
      fprintf(f, "\\u%04x", ch);
    else
      fputc(ch, f);
  }
  fputc('"', f);
}

void
sdr_json_number(FILE *f, double v)
{
  if (isfinite(v))
    fprintf(f, "%.9g", v);
  else
    fputs("null", f);
}

void
sdr_json_range(FILE *f, const char *name, double lo, double hi, double mean, int last)
{
  fprintf(f, "  \"%s\": {\"min\": ", name);
  sdr_json_number(f, lo);
  fputs(", \"max\": ", f);
  sdr_json_number(f, hi);
  fputs(", \"mean\": ", f);
  sdr_json_number(f, mean);
  fputs(last ? "}\n" : "},\n", f);
}
