# placeholder: filled in by the owner of client
