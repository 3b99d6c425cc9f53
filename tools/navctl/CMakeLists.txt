# navctl: the operator's command line for navd's control socket.
add_executable(navctl navctl_main.cpp)
target_link_libraries(navctl PRIVATE navd_control navd_cli)
