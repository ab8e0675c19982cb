# Tests of the dataset readers, on the shared real data (read in place) and hand-made files.
mapserver_test(readers_test
  SOURCES
    kitti_odometry_test.cc
    kitti_oxts_test.cc
    kitti_boxes_test.cc
    kitti_tracking_test.cc
    pcd_test.cc
    ply_test.cc
    squeezeseg_npy_test.cc
    truncation_test.cc
    enu_trajectory_csv_test.cc
  LIBS mapserver_readers)
