# owned by the CNN work: CnnModel (OpenCV dnn) on the committed model, and the tests that run the
# Python training side (parity with PyTorch, smoke training).
set(_cnn_test_defs
  MAPSERVER_DEFAULT_MODEL_DIR="${MAPSERVER_MODEL_DIR}"
  MAPSERVER_DEFAULT_BIN_DIR="${CMAKE_BINARY_DIR}/bin")

mapserver_test(cnn_model_test SOURCES cnn_model_test.cc
  LIBS mapserver_dynamics_cnn mapserver_cnn_dataset mapserver_readers nlohmann_json::nlohmann_json)
target_compile_definitions(cnn_model_test PRIVATE ${_cnn_test_defs})

mapserver_test(cnn_output_tail_test SOURCES cnn_output_tail_test.cc LIBS mapserver_dynamics_cnn)

mapserver_test(cnn_dataset_test SOURCES cnn_dataset_test.cc LIBS mapserver_cnn_dataset mapserver_cnn_npy)

if(MAPSERVER_TORCH_PYTHON)
  mapserver_test(cnn_python_test SOURCES cnn_python_test.cc
    LIBS mapserver_dynamics_cnn mapserver_cnn_dataset mapserver_cnn_npy mapserver_readers nlohmann_json::nlohmann_json)
  target_compile_definitions(cnn_python_test PRIVATE ${_cnn_test_defs}
    MAPSERVER_TORCH_PYTHON="${MAPSERVER_TORCH_PYTHON}"
    MAPSERVER_CNN_TRAINING_DIR="${MAPSERVER_CNN_TRAINING_DIR}")
  add_dependencies(cnn_python_test export_cnn_dataset)
endif()
