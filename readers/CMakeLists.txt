# placeholder: filled in by the owner of readers
