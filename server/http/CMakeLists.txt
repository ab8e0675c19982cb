# The HTTP/1.1 front (event-driven, Boost.Beast on Asio; TLS with OpenSSL). Knows nothing of
# maps: the API handlers (server/api/http_*.cc) speak only its Request / Response types.
mapserver_library(mapserver_http SOURCES http_types.cc http_server.cc tls_files.cc)
target_link_libraries(mapserver_http
  PUBLIC mapserver_core
  PRIVATE Boost::headers OpenSSL::SSL OpenSSL::Crypto spdlog::spdlog Threads::Threads)
# Asio's scheduler, inlined at -O3, trips GCC 12's -Wnull-dereference inside Boost's own headers.
set_source_files_properties(http_server.cc PROPERTIES COMPILE_OPTIONS -Wno-null-dereference)
