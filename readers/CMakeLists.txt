# Dataset readers (KITTI, SemanticKITTI, PCD, PLY, NumPy range images): files -> core types.
# Every reader returns StatusOr and never throws or asserts on input.
mapserver_library(mapserver_readers SOURCES
  file_util.cc
  xz.cc
  lzf.cc
  kitti_velodyne.cc
  semantic_kitti.cc
  kitti_calib.cc
  kitti_odometry.cc
  kitti_oxts.cc
  kitti_boxes.cc
  kitti_tracking.cc
  pcd.cc
  ply.cc
  squeezeseg_npy.cc
  labelled_scans.cc
  enu_trajectory_csv.cc
)
target_link_libraries(mapserver_readers PUBLIC mapserver_common Eigen3::Eigen PRIVATE LibLZMA::LibLZMA)
