# Schunk SDH-2 tactile sensor data in a 2-D grid (schunk_sdh driver, ROS 1 and ROS 2).
# Shipped with slipkb so ROS 2 bags can be read and written without the driver package.
std_msgs/Header header
TactileMatrix[] tactile_matrix
