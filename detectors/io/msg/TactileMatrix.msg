# One tactile pad: cells_y rows of cells_x cells, row-major (schunk_sdh driver).
uint32 matrix_id
int16 cells_x
int16 cells_y
int16[] tactile_array
