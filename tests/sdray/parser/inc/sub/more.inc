// included by ../values.inc, found relative to it
#declare Height = 2;
#declare Radius = Width / 2;
