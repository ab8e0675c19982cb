# The event-driven HTTP front itself over raw loopback sockets (timeouts, limits, streams).
mapserver_test(http_server_test SOURCES http_server_test.cc LIBS mapserver_http PkgConfig::HTTPLIB)
