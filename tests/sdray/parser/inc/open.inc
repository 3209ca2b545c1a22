// opens a block
union {
  sphere { 0, 1 }
