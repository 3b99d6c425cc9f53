# systemd: deployment files (unit, default configuration), installed as-is.
install(FILES navd.service DESTINATION lib/systemd/system)
install(FILES navd.yaml DESTINATION /etc/navd)
