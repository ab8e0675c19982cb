# Road classification of scans (ch. 3.3.3): features on synthetic cells, the committed model on a
# held-out real frame, a quick real retrain, and the training tool's smoke test.
mapserver_test(road_features_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/road_features_test.cc
  LIBS mapserver_road_classifier)
mapserver_test(road_classifier_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/road_classifier_test.cc
  LIBS mapserver_road_dataset)
target_compile_definitions(road_classifier_test PRIVATE MAPSERVER_MODEL_DIR="${MAPSERVER_MODEL_DIR}")
mapserver_test(road_train_smoke_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/road_train_smoke_test.cc
  LIBS mapserver_road_classifier)
target_compile_definitions(road_train_smoke_test PRIVATE MAPSERVER_DEFAULT_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
add_dependencies(road_train_smoke_test train_road_classifier)
