"""The brake ECU: prediction model, NMPC (implicit and explicit), and the ECU process."""
