# CNN dataset export tool and Python training (thesis ch. 5.3-5.4, 7.3.1, 7.4.2).
mapserver_library(mapserver_cnn_npy SOURCES npy_file.cc)
target_link_libraries(mapserver_cnn_npy PUBLIC mapserver_common PRIVATE mapserver_readers)

mapserver_library(mapserver_cnn_dataset SOURCES cnn_dataset.cc)
target_link_libraries(mapserver_cnn_dataset PUBLIC mapserver_dynamics mapserver_readers)

mapserver_executable(export_cnn_dataset SOURCES export_cnn_dataset.cc)
target_link_libraries(export_cnn_dataset PRIVATE mapserver_cnn_dataset mapserver_cnn_npy mapserver_map_labels
  CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_definitions(export_cnn_dataset PRIVATE MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}")

# The Python that runs train_cnn.py (needs torch and numpy; Debian: /usr/bin/python3 with
# python3-torch). Used by the smoke-training and parity tests.
if(NOT MAPSERVER_TORCH_PYTHON)
  find_program(_mapserver_path_python python3 NO_CACHE)
  foreach(_mapserver_py /usr/bin/python3 ${_mapserver_path_python})
    if(EXISTS ${_mapserver_py})
      execute_process(COMMAND ${_mapserver_py} -c "import torch, numpy"
        RESULT_VARIABLE _mapserver_py_rc OUTPUT_QUIET ERROR_QUIET)
      if(_mapserver_py_rc EQUAL 0)
        set(MAPSERVER_TORCH_PYTHON ${_mapserver_py} CACHE FILEPATH "Python 3 with torch and numpy (CNN training and tests)")
        break()
      endif()
    endif()
  endforeach()
endif()
if(NOT MAPSERVER_TORCH_PYTHON)
  message(WARNING "No python3 with torch and numpy found: the CNN training tests are not registered")
endif()
set(MAPSERVER_CNN_TRAINING_DIR ${CMAKE_CURRENT_SOURCE_DIR} CACHE INTERNAL "training/cnn sources")

mapserver_executable(cnn_inference_bench SOURCES cnn_inference_bench.cc)
target_include_directories(cnn_inference_bench SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(cnn_inference_bench PRIVATE mapserver_dynamics_cnn mapserver_cnn_dataset
  CLI11::CLI11 nlohmann_json::nlohmann_json ${OpenCV_LIBS})
target_compile_definitions(cnn_inference_bench PRIVATE
  MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}" MAPSERVER_DEFAULT_MODEL_DIR="${MAPSERVER_MODEL_DIR}")
